"""Shared control: an operator steers an agent and the law keeps the margins (issue 22).

An operator (a person with a joystick, ``teleop_twist_keyboard``, a supervisor node) publishes the
twist it wants on ``/<name>/operator/cmd_vel`` (geometry_msgs/Twist, body frame, REP 103). While its
commands keep coming, the agent does not aim at its goal: it aims at a *virtual goal* chosen so
that the law's own attractors (Eq 1 and Eq 9) give back exactly the operator's twist,

    x_g = x + R(yaw) v / k,        yaw_g = yaw + omega / K,

with ``k`` the linear gain of Eq 1 and ``K`` the angular gain of Eq 9. That twist is then the
initial dynamics of the law and is modulated around the neighbours (Eq 2-6), pushed by the safety
module (Eq 13-15) and stopped by the stop rule like any other: the operator steers, the law keeps
the margins, as nav2's collision monitor filters a teleoperated ``cmd_vel``. The law is not
changed: only its goal is (docs/interpretation.md #35 for what follows from that: the speed limit,
the drag heading and the weaker safety push near an "arrived" goal).

When the operator has been silent for ``operator_timeout_s`` the agent aims at its goal again.
Raw control (the operator's twist replaces the agent's command, no avoidance) is the simulator's
``allow_teleop`` instead.

Pure: no ROS.
"""

from __future__ import annotations

import math
import re
from typing import Optional

import numpy as np

from ..errors import ConfigError

__all__ = ["ANY_OPERATOR", "MAX_YAW_OFFSET", "OperatorInput", "parse_operators", "virtual_goal"]

#: An operator list that lets any node operate.
ANY_OPERATOR = "*"
_NODE_NAME = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")
#: Bound on the virtual goal's heading offset (rad): below pi/2, so that a pi-symmetric rectangle's
#: nearer goal heading (``heading_error``) is the one ahead in the operator's turn, never the one behind.
MAX_YAW_OFFSET = 1.5


def parse_operators(text: str, source: str, field: str) -> tuple[str, ...]:
    """The operators a list names: ``""`` none, ``"*"`` any node, else fully qualified node names,
    comma-separated (``/teleop,/ward/joy``). Raises :class:`ConfigError` (``source``, ``field``)."""
    text = str(text).strip()
    if not text:
        return ()
    if text == ANY_OPERATOR:
        return (ANY_OPERATOR,)
    names = tuple(n.strip() for n in text.split(","))
    for n in names:
        if not _NODE_NAME.fullmatch(n):
            raise ConfigError(source, field, f"must be empty, '*' or fully qualified node names "
                              f"(/name or /namespace/name), comma-separated, got {n!r}")
    return names


def virtual_goal(pose, twist_body, linear_gain: float, angular_gain: float) -> np.ndarray:
    """The goal whose attractors give ``twist_body`` at ``pose`` (Eq 1: ``f = -k (x - x_g)``; Eq 9:
    ``omega = K (phi_g - phi)``), with the heading offset bounded by :data:`MAX_YAW_OFFSET`.

    pose : (3,) [x, y, yaw] (m, m, rad), map. twist_body : (3,) [vx, vy, omega] (m/s, m/s, rad/s),
    body frame. Returns (3,) [x, y, yaw], map. The law bounds the resulting speed (Eq 1's ``vmax``).
    """
    x, y, yaw = (float(v) for v in pose)
    vx, vy, omega = (float(v) for v in twist_body)
    c, s = math.cos(yaw), math.sin(yaw)
    offset = min(max(omega / angular_gain, -MAX_YAW_OFFSET), MAX_YAW_OFFSET)
    return np.array([x + (c * vx - s * vy) / linear_gain, y + (s * vx + c * vy) / linear_gain, yaw + offset])


class OperatorInput:
    """The operator's latest twist and when it came; ``steering`` while it is younger than ``timeout_s``.

    Times are the caller's clock (s). Non-finite twists are the caller's to refuse (``law.inputs``).
    """

    def __init__(self, timeout_s: float):
        self.timeout_s = float(timeout_s)
        self.twist: Optional[np.ndarray] = None
        self.node: Optional[str] = None
        self._at_s = -math.inf

    def command(self, twist_body, node: Optional[str], now_s: float) -> bool:
        """Take a twist (body frame); True when it starts a spell of steering (the operator was silent)."""
        starts = not self.steering(now_s)
        self.twist = np.array(twist_body, float).reshape(3)
        self.node = node
        self._at_s = float(now_s)
        return starts

    def steering(self, now_s: float) -> bool:
        """The operator's last twist is younger than ``timeout_s``."""
        return self.twist is not None and now_s - self._at_s < self.timeout_s

    def goal(self, pose, goal, params, now_s: float):
        """The goal to decide for: the virtual goal of the operator's twist while it steers, else ``goal``.
        ``params``: the law's :class:`~furniture_dsm.law.params.Params` (its gains)."""
        if pose is None or not self.steering(now_s):
            return goal
        return virtual_goal(pose, self.twist, params.modulation.linear_gain, params.drag.angular_gain)
