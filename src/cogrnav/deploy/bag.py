"""ROS 2 bags without a ROS install (the ``deploy`` extra: ``rosbags`` from PyPI).

:func:`run_on_bag` reads a rosbag2 folder (MCAP or sqlite3, as ``ros2 bag record`` writes it),
runs the online agent on its camera frames (``sensor_msgs/msg/Image`` in rgb8 / bgr8 / rgba8 /
bgra8 / mono8, or ``sensor_msgs/msg/CompressedImage``) and writes a new rosbag2 with, per frame
until Done, the decided command as ``geometry_msgs/msg/Twist`` on ``/cmd_vel`` (the open-loop
velocity of :func:`cogrnav.deploy.motion.open_loop`; a zero Twist at Done) and the action name as
``std_msgs/msg/String`` on ``/cogrnav/action``, stamped with the frame's time. Messages are real
CDR (ROS 2 Humble definitions), readable by ``ros2 bag`` and Foxglove.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from cogrnav.deploy.motion import DONE, MotionParams, open_loop
from cogrnav.errors import DataError, UsageError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
TWIST = "geometry_msgs/msg/Twist"
STRING = "std_msgs/msg/String"
CMD_VEL = "/cmd_vel"
ACTION_TOPIC = "/cogrnav/action"
DEFAULT_CAMERA_TOPIC = "/oakd/rgb/preview/image_raw"
"""The TurtleBot4's OAK-D RGB preview topic (``sensor_msgs/Image``)."""


def _rosbags() -> Any:
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise UsageError(
            "reading ROS 2 bags needs the `rosbags` package: pip install 'cogrnav[deploy]'"
        ) from None
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def typestore() -> Any:
    """The ROS 2 Humble message definitions (rosbags' typestore)."""
    return _rosbags()


def image_from_msg(msg: Any, msgtype: str) -> np.ndarray:
    """A ``sensor_msgs`` Image / CompressedImage message -> (H, W, 3) uint8 RGB."""
    if msgtype == COMPRESSED:
        from PIL import Image

        with Image.open(io.BytesIO(bytes(msg.data))) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    enc = str(msg.encoding).lower()
    ch = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}.get(enc)
    if ch is None:
        raise DataError(
            f"sensor_msgs/Image encoding {msg.encoding!r} is not supported "
            "(rgb8, bgr8, rgba8, bgra8, mono8)"
        )
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.asarray(msg.data, dtype=np.uint8).reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if ch == 1:
        return np.repeat(buf, 3, axis=2)
    if enc.startswith("bgr"):
        buf = buf[:, :, [2, 1, 0]]
    return np.ascontiguousarray(buf[:, :, :3])


def image_msg(
    ts: Any, rgb: np.ndarray, stamp_ns: int, frame_id: str = "oakd_rgb_camera_optical_frame"
) -> Any:
    """An rgb8 ``sensor_msgs/msg/Image`` of ``rgb`` (for tests and recordings)."""
    t = ts.types
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id,
    )
    h, w = rgb.shape[:2]
    return t[IMAGE](
        header=header,
        height=h,
        width=w,
        encoding="rgb8",
        is_bigendian=0,
        step=w * 3,
        data=np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1),
    )


def twist_msg(ts: Any, linear_x: float, angular_z: float) -> Any:
    t = ts.types
    v3 = t["geometry_msgs/msg/Vector3"]
    return t[TWIST](
        linear=v3(x=float(linear_x), y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=float(angular_z))
    )


def _storage(name: str) -> Any:
    from rosbags.rosbag2 import StoragePlugin

    return StoragePlugin.MCAP if name == "mcap" else StoragePlugin.SQLITE3


def write_image_bag(
    path: Path, frames: list[np.ndarray], topic: str = DEFAULT_CAMERA_TOPIC,
    storage: str = "mcap", period_ns: int = 200_000_000, compressed: bool = False,
) -> Path:  # fmt: skip
    """A rosbag2 of camera frames (Image rgb8, or CompressedImage JPEG) at ``period_ns``."""
    from rosbags.rosbag2 import Writer

    ts = _rosbags()
    msgtype = COMPRESSED if compressed else IMAGE
    with Writer(Path(path), version=9, storage_plugin=_storage(storage)) as w:
        conn = w.add_connection(topic, msgtype, typestore=ts)
        for i, rgb in enumerate(frames):
            stamp = (i + 1) * period_ns
            msg = image_msg(ts, rgb, stamp)
            if compressed:
                from PIL import Image

                buf = io.BytesIO()
                Image.fromarray(rgb).save(buf, format="JPEG", quality=95)
                msg = ts.types[COMPRESSED](
                    header=msg.header, format="jpeg", data=np.frombuffer(buf.getvalue(), np.uint8)
                )
            w.write(conn, stamp, ts.serialize_cdr(msg, msgtype))
    return Path(path)


def read_frames(path: Path, topic: str | None = None) -> tuple[str, list[tuple[int, np.ndarray]]]:
    """``(topic, [(timestamp_ns, rgb)])`` of a bag's camera topic, in time order."""
    from rosbags.highlevel import AnyReader

    ts = _rosbags()
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such bag")
    with AnyReader([path], default_typestore=ts) as reader:
        cams = [c for c in reader.connections if c.msgtype in (IMAGE, COMPRESSED)]
        if topic is not None:
            cams = [c for c in cams if c.topic == topic]
        if not cams:
            found = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections}))
            raise DataError(
                f"{path}: no camera topic {topic or '(sensor_msgs/Image or CompressedImage)'}; "
                f"the bag holds: {found or 'nothing'}"
            )
        chosen = cams[0].topic
        conns = [c for c in cams if c.topic == chosen]
        frames = [
            (int(t), image_from_msg(reader.deserialize(raw, c.msgtype), c.msgtype))
            for c, t, raw in reader.messages(connections=conns)
        ]
    return chosen, frames


def run_on_bag(
    agent: Any,
    bag_in: Path,
    bag_out: Path,
    target: str,
    topic: str | None = None,
    storage: str = "mcap",
    motion: MotionParams | None = None,
) -> dict[str, Any]:
    """Run ``agent`` (an :class:`~cogrnav.deploy.agent.OnlineAgent`) over a bag's frames until Done;
    write the commands to ``bag_out``. Returns a summary (topic, frames, actions, latency)."""
    from rosbags.rosbag2 import Writer

    ts = _rosbags()
    motion = motion or MotionParams()
    agent.target_index(target)
    chosen, frames = read_frames(Path(bag_in), topic)
    actions: list[str] = []
    seconds: list[float] = []
    agent.reset()
    with Writer(Path(bag_out), version=9, storage_plugin=_storage(storage)) as w:
        cmd = w.add_connection(CMD_VEL, TWIST, typestore=ts)
        act = w.add_connection(ACTION_TOPIC, STRING, typestore=ts)
        for stamp, rgb in frames:
            step = agent.step(rgb, target)
            v, om, _ = open_loop(step.action, motion)
            w.write(cmd, stamp, ts.serialize_cdr(twist_msg(ts, v, om), TWIST))
            w.write(act, stamp, ts.serialize_cdr(ts.types[STRING](data=step.name), STRING))
            actions.append(step.name)
            seconds.append(sum(step.seconds.values()))
            if step.action == DONE:
                break
    return {
        "in": str(bag_in),
        "out": str(bag_out),
        "topic": chosen,
        "frames": len(frames),
        "steps": len(actions),
        "done": bool(actions) and actions[-1] == "Done",
        "actions": actions,
        "mean_step_ms": round(1000 * float(np.mean(seconds)), 2) if seconds else None,
    }


def read_twists(path: Path) -> list[tuple[int, float, float]]:
    """``[(timestamp_ns, linear.x, angular.z)]`` on ``/cmd_vel`` of a bag (tests, inspection)."""
    from rosbags.highlevel import AnyReader

    ts = _rosbags()
    with AnyReader([Path(path)], default_typestore=ts) as reader:
        conns = [c for c in reader.connections if c.topic == CMD_VEL]
        out = []
        for c, t, raw in reader.messages(connections=conns):
            m: Any = reader.deserialize(raw, c.msgtype)
            out.append((int(t), float(m.linear.x), float(m.angular.z)))
    return out
