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

from ..law.frames import wrap
from ..law.jit import njit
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
        if (self._ref is None or stamp_ns < self._ref[0] or source_ns < self._ref[1]
                or stamp_ns == self._last[0]):
            # (the same stamp again: a simulator holding its clock, at its start or waiting for an
            # answer, sends the state again; the wait is no rate: the measurement starts over from here)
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
    Held in arrays (send times (K,) ns, body twists (K, 3)) that :func:`_predict_kernel` reads:
    every compensated answer predicts, so the prediction is one compiled call.
    """

    def __init__(self, keep_s: float):
        self.keep_ns = int(keep_s * NS_PER_S)
        self._times = np.zeros(16, np.int64)
        self._twists = np.zeros((16, 3))
        self._n = 0

    def __len__(self) -> int:
        """How many commands are remembered."""
        return self._n

    def reset(self) -> None:
        self._n = 0

    def sent(self, now_ns: int, twist_body) -> None:
        """A command ``[vx, vy, omega]`` (body frame) went out at ``now_ns`` (system clock)."""
        n = self._n
        if n == len(self._times):  # a high control rate: room for more
            self._times = np.concatenate((self._times, np.zeros(n, np.int64)))
            self._twists = np.concatenate((self._twists, np.zeros((n, 3))))
        self._times[n] = now_ns
        self._twists[n] = twist_body
        n += 1
        # keep the newest one older than the window: it was in effect at the window's start
        cut = now_ns - self.keep_ns
        drop = 0
        while n - drop > 1 and self._times[drop + 1] <= cut:
            drop += 1
        if drop:
            self._times[:n - drop] = self._times[drop:n]
            self._twists[:n - drop] = self._twists[drop:n]
            n -= drop
        self._n = n

    def predict(self, pose, from_ns: int, to_ns: int, rate: float = 1.0, max_s: float = math.inf) -> np.ndarray:
        """``pose`` (3,) at ``from_ns`` moved by the commands in effect until ``to_ns`` (s of wall time
        scaled by ``rate``, the simulated-time rate; at most ``max_s`` of it), each rotated to the
        body's yaw as it turns (:func:`_predict_kernel`)."""
        if rate > 0.0 and math.isfinite(max_s):
            to_ns = min(to_ns, from_ns + int(max_s / rate * NS_PER_S))
        out = np.array(pose, float).reshape(3)
        _predict_kernel(self._times, self._twists, self._n, int(from_ns), int(to_ns), float(rate), out)
        return out


@njit
def _predict_kernel(times, twists, n, from_ns, to_ns, rate, pose):
    """Move ``pose`` (3,) in place by the first ``n`` commands (``times`` (K,) ns, ``twists`` (K, 3)
    body frame), each in effect from its time until the next one's (the last until ``to_ns``),
    clipped to ``[from_ns, to_ns]`` and scaled by ``rate``: each piece one explicit Euler step of
    :func:`~furniture_dsm.law.advance_poses` with the command rotated to the yaw reached
    (:func:`~furniture_dsm.law.body_to_map_twist`)."""
    for k in range(n):
        end = times[k + 1] if k + 1 < n else to_ns
        start, end = max(times[k], from_ns), min(end, to_ns)
        if end <= start:
            continue
        h = (end - start) / NS_PER_S * rate
        c, s = math.cos(pose[2]), math.sin(pose[2])
        vx, vy = c * twists[k, 0] - s * twists[k, 1], s * twists[k, 0] + c * twists[k, 1]
        pose[0] += vx * h
        pose[1] += vy * h
        pose[2] = wrap(pose[2] + twists[k, 2] * h)
