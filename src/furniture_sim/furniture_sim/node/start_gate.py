"""When a run starts: every controlled agent up and subscribed, or the startup timeout.

An agent is up once its ``cmd_vel`` has a publisher and its description arrived; the run starts
when, moreover, every controlled agent's own odometry is subscribed and every controlled agent's
process reads the ward state (so that nobody misses state 0: an agent takes its own state from its
odometry, its neighbours' from the ward state; the agents of a container share one subscription of it,
furniture_dsm.ros.peers). Pure: the node passes in what the graph says, as functions.
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

from furniture_dsm.ros.names import WardNames

__all__ = ["StartGate", "START", "STARTUP_TIMEOUT"]

#: :meth:`StartGate.poll` results.
START = "start"
STARTUP_TIMEOUT = "startup_timeout"


class StartGate:
    """Decides the start of a run.

    Parameters
    ----------
    controlled : the controlled agents' names.
    cmd_publishers : ``name -> number of publishers on /<name>/cmd_vel``.
    described : ``name -> whether /<name>/description arrived``.
    odom_subscribers : ``name -> number of subscriptions of /<name>/odom``.
    ward_readers : ``names -> how many of these agents' processes read the ward state`` (the simulator:
        an agent whose announced cmd_vel publisher's participant holds a ward-state subscription, or
        every agent while the subscriptions are at least as many as the agents).
    startup_timeout_s : give up after this long (s of wall time); 0: never.
    created_s : when the node was created (wall clock, s).
    names : the ward's names, as :meth:`missing` says them (default: the default namespace's).
    """

    def __init__(self, controlled: Sequence[str], *, cmd_publishers: Callable[[str], int],
                 described: Callable[[str], bool], odom_subscribers: Callable[[str], int],
                 ward_readers: Callable[[Sequence[str]], int], startup_timeout_s: float, created_s: float,
                 names: Optional[WardNames] = None):
        self.controlled = list(controlled)
        self.names = names or WardNames()
        self._ward_readers = ward_readers
        self._cmd_publishers = cmd_publishers
        self._described = described
        self._odom_subscribers = odom_subscribers
        self.startup_timeout_s = float(startup_timeout_s)
        self.created_s = float(created_s)
        self.opened = False

    def missing(self) -> list[str]:
        """What the start still waits for, one line per item (empty: ready)."""
        out = []
        for name in self.controlled:
            topic = self.names.agent_topic(name, "cmd_vel")
            if self._cmd_publishers(name) == 0:
                out.append(f"{name} (no {topic} publisher)")
            elif not self._described(name):
                out.append(f"{name} (no description)")
        if not out:
            for name in self.controlled:
                if self._odom_subscribers(name) == 0:
                    out.append(f"{self.names.agent_topic(name, 'odom')} (not subscribed by {name})")
            n, subs = len(self.controlled), self._ward_readers(self.controlled)
            if subs < n:
                out.append(f"{self.names.ward_state} ({subs}/{n} agents)")
        return out

    def poll(self, now_s: float, timeout_s: Optional[float] = None) -> Optional[str]:
        """:data:`START` once ready, :data:`STARTUP_TIMEOUT` once waited longer than the timeout
        (``timeout_s``: a new value, e.g. changed at run time), else None. After START, None."""
        if self.opened:
            return None
        if timeout_s is not None:
            self.startup_timeout_s = float(timeout_s)
        if not self.missing():
            self.opened = True
            return START
        if self.startup_timeout_s and now_s - self.created_s > self.startup_timeout_s:
            return STARTUP_TIMEOUT
        return None
