"""A thin ROS 2 node for a TurtleBot4: camera frame -> online agent -> closed-loop ``/cmd_vel``.

Needs ``rclpy`` (installed with ROS 2 on the robot, not from PyPI), so this module is import-
guarded and untested here. All logic lives elsewhere and is tested without ROS: frame decoding
(:func:`cogrnav.deploy.bag.image_from_msg`), the policy (:class:`cogrnav.deploy.agent.OnlineAgent`)
and the odometry controller (:class:`cogrnav.deploy.motion.ActionExecutor`). This layer only
wires topics, parameters and timers::

    python -m cogrnav.deploy.ros_node --ros-args -p checkpoint:=RUN -p data:=D \
        -p target:=Television -p detector:=hf:/opt/detr-resnet-50

Loop: wait for a fresh camera frame -> decide an action -> execute it on odometry (speeds capped
by ``linear_speed`` / ``angular_speed``) -> repeat. It stops (zero Twist) on Done, after
``max_steps`` actions, when an action times out (blocked), and when the ``~/stop`` service
(``std_srvs/Trigger``) is called; ``~/start`` (Trigger) starts a new episode.
"""

from __future__ import annotations

import math
import sys
from typing import Any

try:  # pragma: no cover - exercised only on a ROS 2 machine
    import rclpy
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import CompressedImage, Image
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
except ImportError:  # pragma: no cover
    rclpy = None
    Node = object

from cogrnav.deploy.bag import COMPRESSED, DEFAULT_CAMERA_TOPIC, IMAGE, image_from_msg
from cogrnav.deploy.motion import DONE, ActionExecutor, MotionParams

PARAMETERS: dict[str, Any] = {
    "checkpoint": "",
    "data": "",
    "target": "Television",
    "detector": "auto",
    "allow_detector_mismatch": False,
    "camera_topic": DEFAULT_CAMERA_TOPIC,
    "compressed": False,
    "odom_topic": "/odom",
    "cmd_vel_topic": "/cmd_vel",
    "linear_speed": 0.2,
    "angular_speed": 0.6,
    "max_steps": 200,
    "control_rate": 20.0,
    "device": "cpu",
}


def _yaw(q: Any) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


class CogrNavNode(Node):  # type: ignore[misc, valid-type]  # pragma: no cover
    def __init__(self) -> None:
        super().__init__("cogrnav")
        for k, v in PARAMETERS.items():
            self.declare_parameter(k, v)
        p = {k: self.get_parameter(k).value for k in PARAMETERS}
        from cogrnav.deploy.agent import load_online_agent

        self.agent = load_online_agent(
            p["checkpoint"], p["data"] or None, p["detector"], p["device"],
            allow_detector_mismatch=bool(p["allow_detector_mismatch"]),
        )  # fmt: skip
        self.target = str(p["target"])
        self.max_steps = int(p["max_steps"])
        self.motion = MotionParams(
            linear_speed=float(p["linear_speed"]), angular_speed=float(p["angular_speed"])
        )
        self.executor_ = ActionExecutor(self.motion)
        self.cmd = self.create_publisher(Twist, p["cmd_vel_topic"], 10)
        self.action_pub = self.create_publisher(String, "~/action", 10)
        msg_cls, self.msgtype = (CompressedImage, COMPRESSED) if p["compressed"] else (Image, IMAGE)
        self.create_subscription(msg_cls, p["camera_topic"], self.on_frame, 1)
        self.create_subscription(Odometry, p["odom_topic"], self.on_odom, 10)
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.create_service(Trigger, "~/start", self.on_start)
        self.create_timer(1.0 / float(p["control_rate"]), self.on_timer)
        self.frame: Any = None
        self.pose: tuple[float, float, float] | None = None
        self.running, self.busy, self.steps = True, False, 0

    def now(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def stop(self, why: str) -> None:
        self.running, self.busy = False, False
        self.cmd.publish(Twist())
        self.get_logger().info(f"stopped: {why}")

    def on_frame(self, msg: Any) -> None:
        self.frame = msg

    def on_odom(self, msg: Any) -> None:
        q = msg.pose.pose
        self.pose = (q.position.x, q.position.y, _yaw(q.orientation))

    def on_stop(self, req: Any, res: Any) -> Any:
        self.stop("stop service")
        res.success = True
        return res

    def on_start(self, req: Any, res: Any) -> Any:
        self.agent.reset()
        self.running, self.busy, self.steps, self.frame = True, False, 0, None
        res.success = True
        return res

    def on_timer(self) -> None:
        if not self.running or self.pose is None:
            return
        if self.busy:
            v, w, finished = self.executor_.update(self.pose, self.now())
            t = Twist()
            t.linear.x, t.angular.z = v, w
            self.cmd.publish(t)
            if finished:
                self.busy, self.frame = False, None  # wait for a frame taken after the motion
                if self.executor_.timed_out:
                    self.stop("action timed out (blocked?)")
            return
        if self.frame is None:
            return
        rgb = image_from_msg(self.frame, self.msgtype)
        step = self.agent.step(rgb, self.target)
        self.steps += 1
        self.action_pub.publish(String(data=step.name))
        if step.action == DONE:
            self.stop("Done")
        elif self.steps >= self.max_steps:
            self.stop(f"max_steps {self.max_steps}")
        else:
            self.executor_.start(step.action, self.pose, self.now())
            self.busy = True


def main(argv: list[str] | None = None) -> int:  # pragma: no cover
    if rclpy is None:
        print(
            "cogrnav.deploy.ros_node needs rclpy: run it on a ROS 2 (Humble/Jazzy) machine with "
            "`source /opt/ros/$ROS_DISTRO/setup.bash`; `cogrnav deploy bag` works without ROS",
            file=sys.stderr,
        )
        return 2
    rclpy.init(args=argv)
    node = CogrNavNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.cmd.publish(Twist())
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
