"""When the agent answers its own odometry: :class:`Responder`.

Each own state is answered once, from one consistent snapshot (every neighbour's state of the same
stamp, :class:`~furniture_dsm.agent.neighbours.PeerTable`); in realtime with decimation and a
watchdog, in lockstep exactly once per stamp. Pure bookkeeping: times are passed in.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .config import NS_PER_S
from .neighbours import PeerTable

__all__ = ["Responder"]


class Responder:
    """Decides when the agent answers its own odometry (pure bookkeeping, times passed in).

    Each own state (its stamp) becomes *pending*; it is answered once every neighbour it waits
    for has a state of at least that stamp, so the agent decides from one snapshot.

    - ``lockstep``: waits for every described neighbour; every stamp is answered exactly once.
    - realtime: waits only for neighbours that were current at the previous answer (the first
      answer waits for every described one). A new own state while one is pending, or the
      watchdog (:meth:`overdue`, a state pending for a whole period), forces the answer with what
      is known. Decimation: a state arriving less than ``0.5 / rate`` after the previously answered
      one is *deferred*, not dropped: it is answered from ``0.5 / rate`` on (by the next callback or
      the watchdog), and a newer own state replaces it. So the agent answers at most about twice
      per period, and never leaves its latest state unanswered (a lockstep simulator would stall).
    """

    #: Decimation slack: a state is deferred only if it comes more than this fraction of a period early.
    DECIMATION_FRACTION = 0.5
    #: :meth:`classify` results: a state after the last answered one; an older one (reordered: drop it);
    #: the last answered one again (the simulator republished it: answer it again, with the same
    #: command); a clock that went back (a restarted simulator, a reset /clock, a replayed bag: the
    #: caller resets, :meth:`reset`, and takes the state as the first of a new run).
    NEW, OLD, REPEAT, REWIND = "new", "old", "repeat", "rewind"

    def __init__(self, lockstep: bool, period_s: float):
        self.lockstep = bool(lockstep)
        self.period_s = float(period_s)
        self.reset()

    def reset(self) -> None:
        """Forget every state: the next own state is the first (a new run)."""
        self.pending_ns: Optional[int] = None
        self.pending_pose: Optional[np.ndarray] = None
        self.last_answered_pose: Optional[np.ndarray] = None
        self.pending_since_s: Optional[float] = None
        self.last_answered_ns: Optional[int] = None
        self.last_answer_s: Optional[float] = None
        self.last_answered_arrival_s: Optional[float] = None
        self.last_own_s: Optional[float] = None
        self._force = False
        self._deferred = False

    def _too_early(self, now_s: float) -> bool:
        return (self.last_answered_arrival_s is not None
                and now_s - self.last_answered_arrival_s < self.DECIMATION_FRACTION * self.period_s)

    def classify(self, stamp_ns: int, pose) -> str:
        """What an own state of ``stamp_ns`` at ``pose`` is, against the last answered one (see
        :data:`NEW` ...): older by more than one period, or of the same stamp at another pose, is
        :data:`REWIND`; of the same stamp and pose :data:`REPEAT`; older by at most a period :data:`OLD`."""
        last = self.last_answered_ns
        if last is None or stamp_ns > last:
            return self.NEW
        if stamp_ns == last:
            same = self.last_answered_pose is not None and np.array_equal(np.asarray(pose, float),
                                                                          self.last_answered_pose)
            return self.REPEAT if same else self.REWIND
        return self.REWIND if (last - stamp_ns) / NS_PER_S > self.period_s else self.OLD

    def repeated(self, now_s: float) -> None:
        """The state answered last came again (:data:`REPEAT`): the odometry is alive (a simulator
        holding its clock sends its state again, e.g. state 0 until every agent answered it), so the
        watchdog (:meth:`odometry_stale`) counts it; it is not answered again."""
        self.last_own_s = now_s

    def own_state(self, stamp_ns: int, now_s: float, pose=None) -> bool:
        """A new own odometry; returns True if it became the pending state (False: already answered)."""
        self.last_own_s = now_s
        if self.last_answered_ns is not None and stamp_ns <= self.last_answered_ns:
            return False  # already answered (a duplicate or an old state)
        self.pending_pose = None if pose is None else np.array(pose, float)
        if self.lockstep:
            self.pending_since_s = now_s
        elif self.pending_ns is None:
            self.pending_since_s = now_s
            self._deferred = self._too_early(now_s)
        elif not self._deferred:
            self._force = True  # the previous one waited for its neighbours: do not wait again
        self.pending_ns = int(stamp_ns)
        return True

    def ready(self, peers: PeerTable, now_s: Optional[float] = None) -> bool:
        """The pending state can be answered now (``now_s``: the time, for a deferred state)."""
        if self.pending_ns is None:
            return False
        if self._deferred:
            if now_s is None or self._too_early(now_s):
                return False
            self._deferred = False
        if self._force:
            return True
        if self.lockstep:
            return not peers.any_lagging(self.pending_ns)
        # the first answer waits for every described neighbour (bounded by the watchdog)
        return not peers.any_lagging(self.pending_ns, self.last_answered_ns)

    @property
    def deferred(self) -> bool:
        """The pending state came too early (decimation) and waits for its time."""
        return self._deferred

    def force(self) -> None:
        """Answer the pending state with what is known, without waiting for its neighbours (the
        state is too old to act on: the answer is a stop, whatever they say)."""
        if self.pending_ns is not None:
            self._force = True

    def overdue(self, now_s: float) -> bool:
        """Realtime watchdog: a state pending for a whole period is answered with what is known."""
        if self.lockstep or self.pending_since_s is None:
            return False
        if now_s - self.pending_since_s >= self.period_s:
            self._force = True
            return True
        return False

    def answered(self, now_s: float) -> int:
        """Mark the pending state answered; returns its stamp."""
        stamp = self.pending_ns
        assert stamp is not None, "answered() without a pending state"
        self.last_answered_ns = stamp
        self.last_answered_pose = self.pending_pose
        self.last_answer_s = now_s
        self.last_answered_arrival_s = self.pending_since_s
        self.pending_ns = None
        self.pending_since_s = None
        self._force = False
        self._deferred = False
        return stamp

    def odometry_stale(self, now_s: float, timeout_s: float) -> bool:
        """Realtime: no own odometry for ``timeout_s`` (never in lockstep, where the simulator waits)."""
        if self.lockstep or self.last_own_s is None:
            return False
        return now_s - self.last_own_s > timeout_s
