"""When a run starts: every controlled agent up and subscribed, or the startup timeout.

An agent is up once its ``cmd_vel`` has a publisher and its description arrived; the run starts
when, moreover, every body's odometry is subscribed by every controlled agent (so that nobody
misses state 0). Pure: the node passes in what the graph says, as functions.
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

from furniture_dsm.ros.convert import agent_topic

__all__ = ["StartGate", "START", "STARTUP_TIMEOUT"]

#: :meth:`StartGate.poll` results.
START = "start"
STARTUP_TIMEOUT = "startup_timeout"


class StartGate:
    """Decides the start of a run.

    Parameters
    ----------
    controlled : the controlled agents' names.
    bodies : every body's name (its odometry must be subscribed by every controlled agent).
    cmd_publishers : ``name -> number of publishers on /<name>/cmd_vel``.
    described : ``name -> whether /<name>/description arrived``.
    odom_subscribers : ``name -> number of subscriptions of /<name>/odom``.
    startup_timeout_s : give up after this long (s of wall time); 0: never.
    created_s : when the node was created (wall clock, s).
    """

    def __init__(self, controlled: Sequence[str], bodies: Sequence[str], *, cmd_publishers: Callable[[str], int],
                 described: Callable[[str], bool], odom_subscribers: Callable[[str], int],
                 startup_timeout_s: float, created_s: float):
        self.controlled = list(controlled)
        self.bodies = list(bodies)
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
            topic = agent_topic(name, "cmd_vel")
            if self._cmd_publishers(name) == 0:
                out.append(f"{name} (no {topic} publisher)")
            elif not self._described(name):
                out.append(f"{name} (no description)")
        if not out:
            n = len(self.controlled)
            for name in self.bodies:
                subs = self._odom_subscribers(name)
                if subs < n:
                    out.append(f"{agent_topic(name, 'odom')} ({subs}/{n} agents)")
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
