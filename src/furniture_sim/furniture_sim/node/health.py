"""The simulator's health, once per report period (``/diagnostics``, 1 Hz), without ROS.

- state: waiting for agents (WARN, with what is missing), running, or ended (and why).
- rate: steps per second of wall time over the period against the nominal 1/dt; in realtime WARN
  below :data:`RATE_WARN_FRACTION` of it (the machine cannot keep up). Lockstep runs as fast as
  the agents answer: reported, never judged.
- clipped commands: commands beyond the speed limits (clipped), non-finite (applied as zero) and
  steps reduced by the acceleration limits, in the period and in all; WARN when any fell in the period.
- foreign publishers: nodes publishing on a ``cmd_vel``, an odometry, a description or a footprint
  they do not own; ERROR.
- ignored commands: commands on a bed's ``cmd_vel`` neither from its agent nor from an allowed
  operator (never applied), by topic and node; ERROR while any come in.
- outside descriptions: descriptions of a running agent from another node (flagged, ignored); ERROR.
- bodies not in the scenario that announce themselves (the agents avoid them); ERROR.
- bad input dropped by the simulator (``rejected_total``).
"""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

from furniture_dsm.health import ERROR, OK, WARN, HealthStatus, summarize

__all__ = ["SimHealth", "RATE_WARN_FRACTION"]

#: Realtime: a step rate below this fraction of 1/dt over a period is a warning.
RATE_WARN_FRACTION = 0.9
#: While starting, the report names this many of the agents waited for (and counts the rest).
WAITING_SHOWN = 3


class SimHealth:
    """Rates the simulator between reports.

    Parameters
    ----------
    status_name : what the status reports on, e.g. ``/furniture_sim: simulator``.
    dt_s : the scenario's step (s). realtime : the stepping mode is realtime.
    """

    def __init__(self, status_name: str, dt_s: float, realtime: bool):
        self.status_name = status_name
        self.nominal_hz = 1.0 / float(dt_s)
        self.realtime = bool(realtime)
        self._last = None  # (time_s, step_index, interventions) at the previous report
        self._ignored_total = 0
        self._last_non_finite = 0

    def report(self, now_s: float, *, step_index: int, started: bool, done: str | None,
               waiting_for: Sequence[str], interventions: Mapping[str, int],
               foreign_publishers: Mapping[str, set],
               ignored_commands: Optional[Mapping[str, Mapping[str, int]]] = None,
               outside_descriptions: Optional[Mapping[str, Mapping[str, int]]] = None, ghosts: Sequence[str] = (),
               rejected: int = 0) -> HealthStatus:
        """The status of the period since the previous report.

        ``interventions``: totals since the start of ``clipped_speed``, ``non_finite`` and
        ``clipped_acceleration``; ``foreign_publishers``: topic -> node names; ``ignored_commands``,
        ``outside_descriptions``: topic -> {node: count} since the start; ``ghosts``: the names of
        bodies not in the scenario seen; ``rejected``: bad messages dropped since the start.
        """
        ignored = {t: dict(v) for t, v in (ignored_commands or {}).items()}
        outside = {t: dict(v) for t, v in (outside_descriptions or {}).items()}
        ignored_total = sum(sum(v.values()) for v in ignored.values())
        new_ignored = ignored_total - self._ignored_total
        self._ignored_total = ignored_total
        total = sum(interventions.values())
        rate = None
        new = total
        if self._last is not None and now_s > self._last[0]:
            rate = (step_index - self._last[1]) / (now_s - self._last[0])
            new = total - self._last[2]
        # the step rate is measured between two reports of a running simulation: a period that began
        # while it waited for its agents (a run that started 0.2 s before this report) is no slow rate
        self._last = (now_s, step_index, total) if started or done is not None else None
        problems = []
        if not started and done is None:
            state = "waiting"
            # starting up is not a problem (OK: information); not starting in time is (the simulator then
            # ends the run at ERROR: "agents did not come up")
            shown = "; ".join(waiting_for[:WAITING_SHOWN])
            more = len(waiting_for) - WAITING_SHOWN
            problems.append((OK, f"starting: waiting for {len(waiting_for)} agent(s): {shown}"
                                 + (f"; {more} more" if more > 0 else "")))
        else:
            state = "running" if done is None else f"ended ({done})"
            if (self.realtime and done is None and rate is not None
                    and rate < RATE_WARN_FRACTION * self.nominal_hz):
                problems.append((WARN, f"step rate {rate:.1f} Hz below {self.nominal_hz:g} Hz"))
        if new:
            # speed and acceleration limits are the plant's, applied every step (information); a non-finite
            # command zeroed is an agent's fault (a user must look)
            bad = interventions.get("non_finite", 0) - self._last_non_finite
            limited = new - bad
            if limited:
                problems.append((OK, f"{limited} commands limited (speed, acceleration)"))
            if bad:
                problems.append((WARN, f"{bad} non-finite commands zeroed"))
        self._last_non_finite = interventions.get("non_finite", 0)
        foreign = sorted({n for names in foreign_publishers.values() for n in names})
        problems += _misuse(foreign, new_ignored, ignored, outside, ghosts)
        level, message = summarize(problems)
        values = (
            ("state", state),
            ("steps", str(step_index)),
            ("rate_hz", "none" if rate is None else f"{rate:.2f}"),
            ("nominal_rate_hz", f"{self.nominal_hz:g}"),
            ("clipped_commands", str(new)),
            ("clipped_commands_total", str(total)),
            *((f"{k}_total", str(v)) for k, v in sorted(interventions.items())),
            ("foreign_publishers", ", ".join(foreign)),
            ("ignored_commands", str(new_ignored)),
            ("ignored_commands_total", str(ignored_total)),
            *((f"ignored {t}", ", ".join(f"{n} x{c}" for n, c in sorted(per.items())))
              for t, per in sorted(ignored.items())),
            ("outside_descriptions", ", ".join(f"{n} on {t} x{c}" for t, per in sorted(outside.items())
                                               for n, c in sorted(per.items()))),
            ("bodies_not_in_scenario", ", ".join(ghosts)),
            ("rejected_total", str(int(rejected))),
        )
        return HealthStatus(self.status_name, "simulator", level, message, values)


def _misuse(foreign: Sequence[str], new_ignored: int, ignored: Mapping[str, Mapping[str, int]],
            outside: Mapping[str, Mapping[str, int]], ghosts: Sequence[str]) -> list:
    """The ERROR problems of a report: foreign publishers, commands ignored in the period, outside
    descriptions and bodies not in the scenario (each ``(level, text)``)."""
    problems = []
    if foreign:
        problems.append((ERROR, f"foreign publishers: {', '.join(foreign)}"))
    if new_ignored:
        who = sorted({f"{n} on {t}" for t, per in ignored.items() for n in per})
        problems.append((ERROR, f"{new_ignored} commands ignored: {', '.join(who)}"))
    if outside:
        who = sorted({f"{n} on {t}" for t, per in outside.items() for n in per})
        problems.append((ERROR, f"outside descriptions: {', '.join(who)}"))
    if ghosts:
        problems.append((ERROR, f"bodies not in the scenario: {', '.join(ghosts)}"))
    return problems
