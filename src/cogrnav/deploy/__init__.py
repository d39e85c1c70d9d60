"""Deployment runtime: the online agent (frame -> action), the continuous closed-loop simulator
(``cogrnav deploy sim``), ROS 2 bags (``cogrnav deploy bag``) and a thin rclpy node.

Sits above :mod:`cogrnav.models` beside :mod:`cogrnav.evaluate`, and reuses the perception and
model input path of training (no second feature implementation).
"""

from cogrnav.deploy.agent import ACTION_NAMES, OnlineAgent, Step, load_online_agent, rows_to_slots

__all__ = ["ACTION_NAMES", "OnlineAgent", "Step", "load_online_agent", "rows_to_slots"]
