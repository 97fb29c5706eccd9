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
    assert s.message == ("stale neighbours: bed2; emergency stop; urgency: priority raised to 2.5 (base 1); "
                         "1 missed deadlines (50 ms)")
    assert s.value("stale_neighbours") == "bed2 (+0.30 m)" and s.value("emergency_stop") == "true"
    h.answered(None, error=True)
    s = _agent_report(h, odometry_age_s=0.7, watchdog_stopped=True)
    assert s.level == ERROR and s.message.startswith("no odometry for 0.7 s: stopped (watchdog); 1 decisions failed")
    assert s.value("missed_deadlines_total") == "1" and s.value("errors_total") == "1"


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
    assert (s.level, s.value("state")) == (WARN, "waiting") and "bed1 (no description)" in s.message
    s = _sim_report(h, 11.0, step_index=20)
    assert s.level == OK and s.value("rate_hz") == "20.00" and s.value("nominal_rate_hz") == "20"
    s = _sim_report(h, 12.0, step_index=30, interventions={"clipped_speed": 4})
    assert s.level == WARN and s.message == "step rate 10.0 Hz below 20 Hz; 4 commands clipped or zeroed"
    s = _sim_report(h, 13.0, step_index=50, interventions={"clipped_speed": 4},
                    foreign_publishers={"/bed1/cmd_vel": {"/intruder"}})
    assert s.level == ERROR and s.message == "foreign publishers: /intruder" and s.value("clipped_commands") == "0"
    assert s.value("clipped_commands_total") == "4" and s.value("clipped_speed_total") == "4"
    assert _sim_report(h, 14.0, step_index=50, done="converged").value("state") == "ended (converged)"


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
