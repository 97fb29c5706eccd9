"""Health as /diagnostics reports it: the agent's (agent/health.py), the simulator's (node/health.py),
and the DiagnosticStatus round trip (ros/diagnostics.py)."""

from __future__ import annotations

from rclpy.serialization import deserialize_message, serialize_message
from diagnostic_msgs.msg import DiagnosticArray

from furniture_dsm.agent.health import AgentHealth
from furniture_dsm.health import ERROR, OK, WARN, HealthStatus, summarize, worst
from furniture_dsm.ros.diagnostics import diagnostic_array, health_from_status
from furniture_sim.bag import deserialize
from furniture_sim.node.health import SimHealth

PERIOD_S = 0.05


def _agent_report(health, **kw):
    args = dict(odometry_age_s=0.01, watchdog_stopped=False, stale={}, priority=1.0, base_priority=1.0)
    return health.report(**{**args, **kw})


def test_a_healthy_agent_is_ok_with_its_latency():
    h = AgentHealth("/bed1/agent: health", "bed1", PERIOD_S)
    for latency in (0.010, 0.020, 0.030):
        h.answered(latency)
    s = _agent_report(h)
    assert (s.level, s.message, s.hardware_id) == (OK, "ok", "bed1")
    assert s.value("control_latency_mean_ms") == "20.00" and s.value("control_latency_max_ms") == "30.00"
    assert s.value("answers") == "3" and s.value("missed_deadlines") == "0"
    assert _agent_report(h).value("answers") == "0"  # a new period


def test_agent_problems_are_rated_and_worst_first():
    h = AgentHealth("/bed1/agent: health", "bed1", PERIOD_S)
    h.answered(0.2, emergency_stop=True)  # late: a missed deadline
    s = _agent_report(h, stale={"bed2": 0.3}, priority=2.5)
    assert s.level == WARN
    # the law's own behaviours (the safety module's stop, yield-hdsm's urgency) are information, after
    # what a user must look at (issue 25: a WARN line must mean something to act on)
    assert s.message == ("stale neighbours: bed2; 1 missed deadlines (50 ms) of 1 answers; emergency stop "
                         "(the safety module); urgency: priority raised to 2.5 (base 1)")
    assert s.value("stale_neighbours") == "bed2 (+0.30 m)" and s.value("emergency_stop") == "true"
    h.answered(0.0, emergency_stop=True)
    assert _agent_report(h, priority=2.5).level == OK  # stopping and yielding: the law at work
    for late in [0.2] + [0.01] * 19:  # one late answer in a second (20 Hz): a hiccup, said at OK
        h.answered(late)
    s = _agent_report(h)
    assert s.level == OK and s.message == "1 missed deadlines (50 ms) of 20 answers"
    for late in [0.2, 0.2] + [0.01] * 18:  # two: more than 5 %, WARN
        h.answered(late)
    assert _agent_report(h).level == WARN
    h.answered(None, error=True)
    s = _agent_report(h, odometry_age_s=0.7, watchdog_stopped=True)
    assert s.level == ERROR and s.message.startswith("no odometry for 0.7 s: stopped (watchdog); 1 decisions failed")
    assert s.value("missed_deadlines_total") == "4" and s.value("errors_total") == "1"


def test_late_states_are_reported_compensated_then_too_late():
    h = AgentHealth("/bed1/agent: health", "bed1", PERIOD_S)
    h.answered(0.01, state_age_s=0.005)
    s = _agent_report(h)
    assert s.level == OK and s.value("state_age_max_ms") == "5.00" and s.value("latency_compensated") == "0"
    h.answered(0.01, state_age_s=0.15, compensated=True)
    s = _agent_report(h)
    assert (s.level, s.message) == (WARN, "latency compensated in 1 answers (states up to 150 ms old)")
    h.answered(0.01, state_age_s=0.15, compensated=True)
    h.answered(0.01, state_age_s=0.6, too_late=True)
    s = _agent_report(h)
    assert s.level == ERROR and s.message == "1 own states too old to act on (up to 600 ms): stopped (overloaded?)"
    assert s.value("too_late") == "1" and s.value("too_late_total") == "1" and s.value("latency_compensated") == "1"
    assert _agent_report(h).level == OK and h.too_late_total == 1


def test_one_compensated_state_among_a_periods_answers_is_reported_at_ok():
    """One late state in a second of answers is a busy machine's hiccup (as one missed deadline is): said,
    at OK; more than 5 % of the period's answers is WARN."""
    h = AgentHealth("/bed1/agent: health", "bed1", PERIOD_S)
    for k in range(20):
        h.answered(0.01, state_age_s=0.15 if k == 0 else 0.005, compensated=k == 0)
    s = _agent_report(h)
    assert (s.level, s.message) == (OK, "latency compensated in 1 answers (states up to 150 ms old)")
    for k in range(20):
        h.answered(0.01, state_age_s=0.15 if k < 2 else 0.005, compensated=k < 2)
    assert _agent_report(h).level == WARN


def test_the_first_partial_period_does_not_warn_for_one_late_answer():
    """An agent starts in the middle of a report period: 1 late answer of its first 7 is still one of a
    full period's 20 (1 s at 20 Hz), a hiccup at OK; 2 of 7 are 10 % of a full period, WARN."""
    h = AgentHealth("/bed1/agent: health", "bed1", PERIOD_S, report_period_s=1.0)
    for late in [0.2] + [0.01] * 6:
        h.answered(late, state_age_s=0.005)
    s = _agent_report(h)
    assert (s.level, s.message) == (OK, "1 missed deadlines (50 ms) of 7 answers")
    for late in [0.2, 0.2] + [0.01] * 5:
        h.answered(late)
    assert _agent_report(h).level == WARN
    h.answered(0.01, state_age_s=0.15, compensated=True)  # one compensated state, likewise
    assert _agent_report(h).level == OK
    without = AgentHealth("/bed1/agent: health", "bed1", PERIOD_S)  # counted against the period's own answers
    for late in [0.2] + [0.01] * 6:
        without.answered(late)
    assert _agent_report(without).level == WARN


def test_lockstep_has_no_deadline():
    h = AgentHealth("/bed1/agent: health", "bed1", None)
    h.answered(5.0)
    assert _agent_report(h).level == OK


def _sim_report(h, now, **kw):
    args = dict(step_index=0, started=True, done=None, waiting_for=[], interventions={"clipped_speed": 0},
                foreign_publishers={})
    return h.report(now, **{**args, **kw})


def test_simulator_rate_clipping_foreign_publishers_and_state():
    h = SimHealth("/furniture_sim: simulator", 0.05, realtime=True)
    s = _sim_report(h, 10.0, started=False, waiting_for=["bed1 (no description)"])
    assert (s.level, s.value("state")) == (OK, "waiting")  # starting up is information, not a problem
    assert s.message == "starting: waiting for 1 agent(s): bed1 (no description)"
    s = SimHealth("x", 0.05, realtime=True).report(0.0, step_index=0, started=False, done=None, foreign_publishers={},
                                                  waiting_for=[f"bed{i} (no description)" for i in range(30)],
                                                  interventions={})
    assert s.level == OK and s.message.endswith("bed2 (no description); 27 more") and len(s.message) < 200
    # started 0.1 s before this report: the period began while waiting, so it says nothing of the rate
    # (a ward run's summary read "WARN (1/21): step rate 4.1 Hz below 20 Hz" for its start)
    s = _sim_report(h, 11.0, step_index=2)
    assert s.level == OK and s.value("rate_hz") == "none"
    s = _sim_report(h, 11.5, step_index=12)
    assert s.level == OK and s.value("rate_hz") == "20.00" and s.value("nominal_rate_hz") == "20"
    s = _sim_report(h, 12.0, step_index=17, interventions={"clipped_speed": 4})
    assert s.level == WARN and s.message == "step rate 10.0 Hz below 20 Hz; 4 commands limited (speed, acceleration)"
    s = _sim_report(h, 12.5, step_index=27, interventions={"clipped_speed": 6})
    assert s.level == OK and s.message == "2 commands limited (speed, acceleration)"  # the plant's limits: information
    s = _sim_report(h, 12.6, step_index=29, interventions={"clipped_speed": 6, "non_finite": 1})
    assert s.level == WARN and s.message == "1 non-finite commands zeroed"  # an agent's fault: look
    s = _sim_report(h, 13.0, step_index=37, interventions={"clipped_speed": 6, "non_finite": 1},
                    foreign_publishers={"/bed1/cmd_vel": {"/intruder"}})
    assert s.level == ERROR and s.message == "foreign publishers: /intruder" and s.value("clipped_commands") == "0"
    assert s.value("clipped_commands_total") == "7" and s.value("clipped_speed_total") == "6"
    assert _sim_report(h, 14.0, step_index=37, done="converged").value("state") == "ended (converged)"


def test_lockstep_rate_is_reported_not_judged():
    h = SimHealth("/furniture_sim: simulator", 0.05, realtime=False)
    _sim_report(h, 0.0)
    assert _sim_report(h, 1.0, step_index=3).level == OK


def test_diagnostic_array_round_trip_through_rclpy_and_rosbags():
    status = HealthStatus("/bed1/agent: health", "bed1", WARN, "emergency stop", (("priority", "1"),))
    data = serialize_message(diagnostic_array([status], 1_500_000_000))
    msg = deserialize_message(data, DiagnosticArray)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    assert health_from_status(msg.status[0]) == status
    assert health_from_status(deserialize("diagnostic_msgs/msg/DiagnosticArray", data).status[0]) == status


def test_levels():
    assert worst([]) == OK and worst([OK, ERROR, WARN]) == ERROR
    assert summarize([]) == (OK, "ok") and summarize([(WARN, "a"), (ERROR, "b")]) == (ERROR, "b; a")


def test_the_run_summary_names_the_main_cause_of_each_worst_level_with_counts():
    """The summary's diagnostics lines: the worst level, in how many reports, and the problem reported most
    often at that level (numbers aside), not merely the first one."""
    from furniture_sim.run_support import diagnostics_summary

    def st(name, level, message):
        return HealthStatus(name, "x", level, message, ())

    lines = diagnostics_summary([
        st("/bed1/agent: health", WARN, "emergency stop"),
        st("/bed1/agent: health", WARN, "1 missed deadlines (50 ms); emergency stop"),
        st("/bed1/agent: health", WARN, "3 missed deadlines (50 ms)"),
        st("/bed1/agent: health", OK, "ok"),
        st("/sim: simulator", OK, "starting: waiting for 3 agent(s): a; b; c"),
        st("/sim: simulator", OK, "ok"),
    ])
    assert lines[1:] == ["  /bed1/agent: health: WARN (3/4): 3 missed deadlines (50 ms) (the main cause in 2 of them)",
                         "  /sim: simulator: OK (2/2)"]
