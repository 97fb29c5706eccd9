"""How late the agent's command takes effect, and where its own commands took it meanwhile (docs/latency.md).

- :class:`LatencyClock`: the age of an own state in stamp time, from its publication time.
- :class:`CommandHistory`: the commands the agent sent lately, to predict its own pose (a Smith
  predictor).

The neighbours' side of the compensation (:func:`~furniture_dsm.agent.decision.predict`) and when it
applies are in :mod:`furniture_dsm.agent.decision`.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..law import advance_poses, body_to_map_twist
from .config import NS_PER_S

__all__ = ["LatencyClock", "CommandHistory"]


class LatencyClock:
    """How long after its stamp an own state's command takes effect (realtime; docs/latency.md).

    The age of the state in wall time is ``now - source`` (its publication as DDS stamped it, the
    publisher's system clock). Stamps are simulated time, which runs slower than the wall when the
    simulator is overloaded: the age is scaled by the rate at which stamps advanced against
    publication times over the last :data:`WINDOW_S` or more (at most 1; 1 until measured).
    """

    #: s of publication time over which the stamps' rate is measured.
    WINDOW_S = 1.0

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        """A new run: forget the rate."""
        self._ref: Optional[tuple[int, int]] = None
        self._last: Optional[tuple[int, int]] = None
        self.rate = 1.0

    def observe(self, stamp_ns: int, source_ns: int) -> None:
        """An own state of ``stamp_ns`` published at ``source_ns`` (ns, system clock)."""
        if self._ref is None or stamp_ns < self._ref[0] or source_ns < self._ref[1]:
            self._ref = self._last = (stamp_ns, source_ns)
            return
        ds, dw = stamp_ns - self._ref[0], source_ns - self._ref[1]
        if dw >= self.WINDOW_S * NS_PER_S:
            self.rate = min(max(ds / dw, 0.0), 1.0)
            self._ref = self._last
        self._last = (stamp_ns, source_ns)

    def horizon_s(self, source_ns: int, now_ns: int) -> float:
        """The state's age in stamp time (s, >= 0)."""
        return max(now_ns - source_ns, 0) / NS_PER_S * self.rate


class CommandHistory:
    """The commands the agent sent lately, to predict where they took it (docs/latency.md).

    Between the publication of its state and the moment it decides, the agent moved with the
    commands it had sent: the last one sent before the publication, then each later one until
    the next (a Smith predictor: the own part of the delay is known exactly, up to the
    simulator's acceleration limit and tick). ``keep_s``: how long a command is remembered.
    """

    def __init__(self, keep_s: float):
        self.keep_ns = int(keep_s * NS_PER_S)
        self._sent: list[tuple[int, np.ndarray]] = []

    def reset(self) -> None:
        self._sent = []

    def sent(self, now_ns: int, twist_body) -> None:
        """A command ``[vx, vy, omega]`` (body frame) went out at ``now_ns`` (system clock)."""
        self._sent.append((int(now_ns), np.asarray(twist_body, float)))
        # keep the newest one older than the window: it was in effect at the window's start
        cut = now_ns - self.keep_ns
        while len(self._sent) > 1 and self._sent[1][0] <= cut:
            self._sent.pop(0)

    def predict(self, pose, from_ns: int, to_ns: int, rate: float = 1.0, max_s: float = math.inf) -> np.ndarray:
        """``pose`` (3,) at ``from_ns`` moved by the commands in effect until ``to_ns`` (s of wall time
        scaled by ``rate``, the simulated-time rate; at most ``max_s`` of it), each rotated to the
        body's yaw as it turns."""
        if rate > 0.0 and math.isfinite(max_s):
            to_ns = min(to_ns, from_ns + int(max_s / rate * NS_PER_S))
        p = np.asarray(pose, float).reshape(1, 3)
        for k, (t, twist) in enumerate(self._sent):
            end = self._sent[k + 1][0] if k + 1 < len(self._sent) else to_ns
            start, end = max(t, from_ns), min(end, to_ns)
            if end <= start:
                continue
            p = advance_poses(p, body_to_map_twist(twist, p[0, 2]).reshape(1, 3), (end - start) / NS_PER_S * rate)
        return p[0]
