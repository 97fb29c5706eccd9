"""An agent's health, once per report period (``/diagnostics``, 1 Hz), without ROS.

What is reported, and when it is not OK:

- odometry watchdog: the age of the own odometry (s); ERROR while the watchdog holds the agent
  stopped (no odometry for ``odom_timeout_s``).
- stale neighbours: those avoided with a grown margin in the last decision; WARN.
- emergency stop: the control law's emergency stop in the last decision; OK (information: the
  safety module doing its job, Eq 15-16; nothing for a user to do).
- urgency: the effective priority against the configured one (yield-hdsm raises it while the
  agent makes no progress); OK (information: the law's own behaviour).
- control latency: from the arrival of an own odometry to the command answering it (ms, mean and
  max over the period).
- missed deadlines (realtime): answers later than one control period after their odometry arrived;
  WARN when more than :data:`MISSED_WARN_FRACTION` of the period's answers missed it (one late
  answer in a second is a busy machine's hiccup: reported at OK; the total since the start is
  reported too). In lockstep the
  simulator waits for every answer: there is no deadline.
- state age (realtime): how old the own odometry answered was when answered (ms, max over the
  period; docs/latency.md); WARN when the latency was compensated (older than
  ``latency_threshold_s``) in more than :data:`MISSED_WARN_FRACTION` of the period's answers (fewer:
  reported at OK, as missed deadlines are), ERROR when a state was too old to act on (``max_latency_s``: the agent
  commanded zero; an overloaded machine).
- errors: decisions that failed (the agent commanded zero); ERROR when any fell in the period.
- bad input and foreign messages: messages dropped as bad (too large, malformed, non-finite,
  absurd, ...; ``rejected_total`` and per kind) and messages ignored because another publisher
  than the one a topic is taken from sent them (``foreign_total``: a second simulator, a replayed
  bag, a spoofed description); WARN when any fell in the period. ``run_scenario.sh``'s summary
  adds them up from the bag.
- neighbours: the bodies avoided in the last decision (the summary checks each is in the bag).
- restarts: new runs seen (a clock that went back, a new simulator); WARN in the period of one.
"""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

import numpy as np

from ..health import ERROR, OK, WARN, HealthStatus, summarize

__all__ = ["AgentHealth", "MISSED_WARN_FRACTION"]

#: More than this fraction of a report period's answers late: WARN (at 20 Hz, 2 of 20 in a second).
MISSED_WARN_FRACTION = 0.05


class AgentHealth:
    """Collects one agent's answers between reports and rates them.

    Parameters
    ----------
    status_name : what the status reports on, e.g. ``/bed1/agent: health``.
    agent : the agent's name (the status's hardware id).
    deadline_s : an answer later than this after its odometry missed its deadline (s: the control
        period in realtime); None: no deadline (lockstep).
    report_period_s : the time between two reports (s); with a deadline, a period's share of late
        answers is counted against at least the answers a full period holds (``report_period_s /
        deadline_s``), so the first, partial period (the agent started in the middle of it) does not
        WARN for one late answer of seven. None: against the answers the period had.
    """

    def __init__(self, status_name: str, agent: str, deadline_s: Optional[float],
                 report_period_s: Optional[float] = None):
        self.status_name = status_name
        self.agent = agent
        self.deadline_s = None if deadline_s is None else float(deadline_s)
        self.report_period_s = None if report_period_s is None else float(report_period_s)
        self.missed_total = 0
        self.errors_total = 0
        self._latency_s: list[float] = []
        self._missed = 0
        self._errors = 0
        self._bad_input = 0
        self.bad_input_total = 0
        self._emergency_stop = False
        self._state_age_s: list[float] = []
        self._compensated = 0
        self._too_late = 0
        self.too_late_total = 0
        self._neighbours: tuple = ()
        self._last_counts = (0, 0, 0)  # rejected, foreign, restarts at the previous report

    def answered(self, latency_s: Optional[float], emergency_stop: bool = False, error: bool = False,
                 neighbours: Sequence[str] = (), state_age_s: Optional[float] = None, compensated: bool = False,
                 too_late: bool = False, bad_input: bool = False) -> None:
        """One answer: ``latency_s`` from its odometry's arrival (None: unknown), the decision's
        emergency stop, or a failed decision; ``neighbours``: the bodies it avoided;
        ``state_age_s``: the own state's age when answered, ``compensated`` / ``too_late``: what
        the decision did about it; ``bad_input``: the law stopped on a neighbour outside its bounds."""
        self._neighbours = tuple(neighbours)
        if bad_input:
            self._bad_input += 1
            self.bad_input_total += 1
        if state_age_s is not None:
            self._state_age_s.append(float(state_age_s))
        self._compensated += bool(compensated)
        if too_late:
            self._too_late += 1
            self.too_late_total += 1
        if latency_s is not None:
            self._latency_s.append(float(latency_s))
            if self.deadline_s is not None and latency_s > self.deadline_s:
                self._missed += 1
                self.missed_total += 1
        if error:
            self._errors += 1
            self.errors_total += 1
        self._emergency_stop = bool(emergency_stop)

    def report(self, *, odometry_age_s: Optional[float], watchdog_stopped: bool, stale: Mapping[str, float],
               priority: float, base_priority: float, rejected: Optional[Mapping[str, int]] = None,
               foreign: Optional[Mapping[str, int]] = None, restarts: int = 0, run_ended: Optional[str] = None,
               run_commands: int = 0, operator: Optional[str] = None, operator_commands: int = 0) -> HealthStatus:
        """The status of the period since the previous report (which starts a new one).

        ``odometry_age_s``: since the last own odometry (None: none yet); ``stale``: stale
        neighbour -> margin growth (m); ``priority``: the effective one, ``base_priority`` the
        configured one; ``rejected``: bad messages dropped since the start, by ``topic: field``;
        ``foreign``: messages ignored since the start, by topic; ``restarts``: new runs since the start;
        ``run_ended``: why the simulator ended the run (None while it runs), ``run_commands``: the
        commands sent in this run (the simulator waits for as many before it closes its bag);
        ``operator``: the node steering the agent now (shared control, None: its goal),
        ``operator_commands``: operator twists taken since the start.
        """
        rejected, foreign = dict(rejected or {}), dict(foreign or {})
        counts = (sum(rejected.values()), sum(foreign.values()), int(restarts))
        new = tuple(c - p for c, p in zip(counts, self._last_counts))
        self._last_counts = counts
        problems = self._problems(odometry_age_s, watchdog_stopped, stale, priority, base_priority, run_ended,
                                  operator, new, foreign)
        level, message = summarize(problems)
        values = (*self._values(odometry_age_s, watchdog_stopped, stale, priority, base_priority),
                  ("rejected_total", str(counts[0])),
                  *((f"rejected {k}", str(v)) for k, v in sorted(rejected.items())),
                  ("foreign_total", str(counts[1])),
                  *((f"foreign {k}", str(v)) for k, v in sorted(foreign.items())),
                  ("restarts_total", str(counts[2])),
                  ("run", "running" if run_ended is None else f"ended: {run_ended}"),
                  ("run_commands", str(int(run_commands))),
                  ("operator", operator or "none"),
                  ("operator_commands", str(int(operator_commands))))
        self._latency_s.clear()
        self._state_age_s.clear()
        self._compensated = self._too_late = 0
        self._missed = 0
        self._errors = 0
        self._bad_input = 0
        return HealthStatus(self.status_name, self.agent, level, message, values)

    def _problems(self, odometry_age_s, watchdog_stopped, stale, priority, base_priority, run_ended, operator,
                  new: tuple, foreign: Mapping[str, int]) -> list:
        """The period's ``(level, text)`` findings, in the order the message lists them (see the module);
        ``new``: the bad, foreign and restart counts of this period."""
        new_rejected, new_foreign, new_restarts = new
        problems = []
        if run_ended is not None:
            problems.append((OK, f"the run ended ({run_ended}): stopped"))
        elif watchdog_stopped:
            problems.append((ERROR, f"no odometry for {odometry_age_s or 0.0:.1f} s: stopped (watchdog)"))
        if operator is not None:
            problems.append((OK, f"shared control: operator {operator} steers (the law keeps the margins)"))
        if self._errors:
            problems.append((ERROR, f"{self._errors} decisions failed (commanded zero)"))
        if self._bad_input:
            problems.append((ERROR, f"{self._bad_input} answers stopped by the law's input check (a neighbour's "
                                    "state or description outside params.inputs; bad_input)"))
        age_ms = np.asarray(self._state_age_s) * 1e3
        if self._too_late:
            problems.append((ERROR, f"{self._too_late} own states too old to act on (up to {age_ms.max():.0f} ms): "
                                    "stopped (overloaded?)"))
        elif self._compensated:  # as missed deadlines: one late state in a period is a hiccup, reported at OK
            level = WARN if self._compensated > MISSED_WARN_FRACTION * self._period_answers() else OK
            problems.append((level, f"latency compensated in {self._compensated} answers (states up to "
                                    f"{age_ms.max():.0f} ms old)"))
        if stale:
            problems.append((WARN, f"stale neighbours: {', '.join(sorted(stale))}"))
        if self._emergency_stop:
            problems.append((OK, "emergency stop (the safety module)"))
        if priority > base_priority:
            problems.append((OK, f"urgency: priority raised to {priority:g} (base {base_priority:g})"))
        if self._missed:
            level = WARN if self._missed > MISSED_WARN_FRACTION * self._period_answers() else OK
            problems.append((level, f"{self._missed} missed deadlines ({self.deadline_s * 1e3:g} ms) "
                                    f"of {len(self._latency_s)} answers"))
        if new_rejected:
            problems.append((WARN, f"{new_rejected} bad messages dropped"))
        if new_foreign:
            problems.append((WARN, f"{new_foreign} messages of foreign publishers ignored "
                                   f"({', '.join(sorted(foreign))})"))
        if new_restarts:
            problems.append((WARN, "restarted: a new run (the clock went back or a new simulator)"))
        return problems

    def _period_answers(self) -> int:
        """The answers a share of late ones is counted against: this period's, at least a full period's."""
        full = (0 if self.deadline_s is None or self.report_period_s is None
                else int(round(self.report_period_s / self.deadline_s)))
        return max(len(self._latency_s), full, 1)

    def _values(self, odometry_age_s, watchdog_stopped, stale, priority, base_priority) -> tuple:
        """The period's key-value pairs about the answers (the counters since the start follow them)."""
        lat = np.asarray(self._latency_s) * 1e3
        age_ms = np.asarray(self._state_age_s) * 1e3
        return (
            ("odometry_age_s", "none" if odometry_age_s is None else f"{odometry_age_s:.3f}"),
            ("watchdog_stopped", str(bool(watchdog_stopped)).lower()),
            ("stale_neighbours", ", ".join(f"{n} (+{g:.2f} m)" for n, g in sorted(stale.items()))),
            ("emergency_stop", str(self._emergency_stop).lower()),
            ("priority", f"{priority:g}"),
            ("base_priority", f"{base_priority:g}"),
            ("answers", str(lat.size)),
            ("control_latency_mean_ms", f"{lat.mean():.2f}" if lat.size else "none"),
            ("control_latency_max_ms", f"{lat.max():.2f}" if lat.size else "none"),
            ("state_age_max_ms", f"{age_ms.max():.2f}" if age_ms.size else "none"),
            ("latency_compensated", str(self._compensated)),
            ("too_late", str(self._too_late)),
            ("too_late_total", str(self.too_late_total)),
            ("missed_deadlines", str(self._missed)),
            ("missed_deadlines_total", str(self.missed_total)),
            ("errors_total", str(self.errors_total)),
            ("bad_input_total", str(self.bad_input_total)),
            ("neighbours", ", ".join(self._neighbours)),
        )
