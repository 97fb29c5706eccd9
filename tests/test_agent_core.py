"""furniture_dsm.agent: the agent's parameters, neighbour table, answering rule and decision (config,
neighbours, responder, progress, throttle, decision), and the compatibility module agent.core."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from furniture_dsm.agent.config import AGENT_PARAMETERS, agent_config
from furniture_dsm.agent.decision import decide, own_bodies
from furniture_dsm.agent.neighbours import PeerTable
from furniture_dsm.agent.progress import UrgencyTracker
from furniture_dsm.agent.responder import Responder
from furniture_dsm.agent.throttle import WarningThrottle
from furniture_dsm.law import Circle, Rectangle, map_to_body_twist
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import load_params

BED = Rectangle(2.0, 1.0, 0.9)


def test_defaults_are_a_bed_holding_its_place():
    cfg = agent_config({"name": "bed1"})
    assert cfg.footprint == BED
    assert cfg.goal is None and cfg.priority == 1.0 and cfg.rate_hz == 20.0 and not cfg.lockstep
    assert cfg.law == load_params().law
    assert [p.name for p in AGENT_PARAMETERS][0] == "name"
    assert all(p.doc and p.describe() for p in AGENT_PARAMETERS)
    assert {"length", "width", "radius"} <= {p.name for p in AGENT_PARAMETERS}  # every kind's dimensions


def test_circle_and_control_points():
    cfg = agent_config({"name": "p", "shape": "circle", "radius": 0.25, "margin": 0.3,
                        "control_points": [0.0, 0.0]})
    assert cfg.footprint == Circle(0.25, 0.3, [(0.0, 0.0)])
    assert agent_config({"name": "b", "control_points": [0.5, 0, -0.5, 0]}).footprint.control_points == (
        (0.5, 0.0), (-0.5, 0.0))


@pytest.mark.parametrize("values, field, problem", [
    ({"name": ""}, "name", "must match"),
    ({"name": "1bed"}, "name", "must match"),
    ({"shape": "square"}, "shape", "must be one of rectangle, circle, got 'square'"),
    ({"length": 0}, "length", "must be > 0, got 0"),
    ({"width": float("nan")}, "width", "must be finite"),
    ({"length": True}, "length", "must be a number"),
    ({"shape": "circle", "radius": -1.0}, "radius", "must be > 0"),
    ({"margin": -0.1}, "margin", "must be >= 0"),
    ({"control_points": [1.0]}, "control_points", "must hold pairs"),
    ({"control_points": "0,0"}, "control_points", "must be a list of numbers"),
    ({"priority": -2}, "priority", "must be > 0"),
    ({"goal": [1.0, 2.0, 3.0, 4.0]}, "goal", "must be [x, y, yaw]"),
    ({"goal": [1.0, float("inf"), 0.0]}, "goal[1]", "must be finite"),
    ({"rate": 2000.0}, "rate", "must be <= 1000"),
    ({"lockstep": "yes"}, "lockstep", "must be true or false"),
    ({"odom_timeout_s": 0.0}, "odom_timeout_s", "must be > 0"),
    ({"discovery_period_s": -1}, "discovery_period_s", "must be > 0"),
    ({"law": "orca"}, "law", "unknown law 'orca'"),
    ({"params_file": "/nonexistent.yaml"}, "params_file", "cannot read file"),
    ({"speed": 1.0}, "speed", "unknown parameter"),
])
def test_invalid_parameters(values, field, problem):
    with pytest.raises(ConfigError) as err:
        agent_config({"name": "bed1", **values})
    assert err.value.source == "parameter" and err.value.field == field
    assert problem in err.value.problem
    assert str(err.value).startswith(f"parameter: {field}: ")


def test_peer_table_snapshot_is_in_name_order_and_complete_peers_only():
    t = PeerTable()
    t.describe("zeta", BED, 1.0)
    t.describe("alpha", Circle(0.3, 0.2), 2.0)
    t.observe("zeta", 5, [1.0, 2.0, 0.0], [0.1, 0.0, 0.0])
    t.observe("beta", 5, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # odometry but no description yet
    names, bodies = t.bodies()
    assert names == ["zeta"] and len(bodies) == 1
    t.observe("alpha", 4, [3.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    names, bodies = t.bodies()
    assert names == ["alpha", "zeta"]
    np.testing.assert_array_equal(bodies.pose[:, 0], [3.0, 1.0])
    np.testing.assert_array_equal(bodies.priority, [2.0, 1.0])
    assert t.lagging(5) == ["alpha"]
    assert t.lagging(5, since_ns=5) == []  # alpha already lagged at 4: not waited for
    assert t.forget("alpha") and not t.forget("alpha")
    assert t.bodies()[0] == ["zeta"]


def test_empty_peer_table_gives_an_empty_snapshot():
    names, bodies = PeerTable().bodies()
    assert names == [] and len(bodies) == 0


def _table(stamps: dict) -> PeerTable:
    t = PeerTable()
    for name, stamp in stamps.items():
        t.describe(name, BED, 1.0)
        if stamp is not None:
            t.observe(name, stamp, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    return t


def test_lockstep_answers_each_state_once_after_every_neighbour():
    r = Responder(lockstep=True, period_s=0.05)
    peers = _table({"b": None, "c": 0})
    assert r.own_state(0, now_s=0.0)
    assert not r.ready(peers, 0.0)  # b has no state of stamp 0
    peers.observe("b", 0, [0, 0, 0], [0, 0, 0])
    assert r.ready(peers)
    assert r.answered(0.001) == 0
    assert not r.own_state(0, now_s=0.002)  # the same state again: ignored
    assert r.own_state(50, now_s=0.003)  # lockstep never decimates
    assert not r.ready(peers)
    assert not r.overdue(100.0) and not r.odometry_stale(100.0, 0.5)


def test_realtime_waits_only_for_current_neighbours_and_is_forced_by_the_next_state():
    r = Responder(lockstep=False, period_s=0.05)
    peers = _table({"b": 0, "c": 0})
    r.own_state(0, 0.0)
    assert r.ready(peers)
    r.answered(0.001)
    peers.observe("b", 50, [0, 0, 0], [0, 0, 0])
    assert r.own_state(50, 0.05)
    assert not r.ready(peers)  # c was current at stamp 0: wait for its stamp 50
    assert r.own_state(100, 0.10)  # a newer own state while one is pending: answer now
    assert r.pending_ns == 100 and r.ready(peers)
    r.answered(0.101)
    # c lags (its state is older than the last answer): not waited for any more
    peers.observe("b", 150, [0, 0, 0], [0, 0, 0])
    assert r.own_state(150, 0.15) and r.ready(peers)


def test_realtime_defers_states_arriving_more_than_twice_per_period():
    r = Responder(lockstep=False, period_s=0.1)
    peers = PeerTable()
    assert r.own_state(0, 0.0) and r.ready(peers, 0.0)
    r.answered(0.03)  # a slow answer does not shift the schedule
    assert r.own_state(1, 0.04) and r.deferred
    assert not r.ready(peers, 0.045)
    assert r.own_state(2, 0.048) and r.deferred and r.pending_ns == 2  # replaced, still deferred
    assert r.ready(peers, 0.05)  # half a period after the last answered state
    assert r.answered(0.05) == 2
    assert r.own_state(3, 0.11) and not r.deferred and r.ready(peers, 0.11)


def test_realtime_deferred_state_is_never_dropped():
    """A lockstep simulator stepping fast waits for this answer: the watchdog must give it."""
    r = Responder(lockstep=False, period_s=0.1)
    peers = PeerTable()
    r.own_state(0, 0.0)
    r.answered(0.0)
    r.own_state(1, 0.01)
    assert not r.ready(peers, 0.02)
    assert r.ready(peers, 0.06)  # the watchdog's next call answers it


def test_realtime_watchdog():
    r = Responder(lockstep=False, period_s=0.05)
    peers = _table({"b": 0})
    r.own_state(0, 0.0)
    r.answered(0.0)
    r.own_state(50, 0.05)
    assert not r.ready(peers)
    assert not r.overdue(0.07)
    assert r.overdue(0.11) and r.ready(peers)
    assert not r.odometry_stale(0.5, 0.5) and r.odometry_stale(0.6, 0.5)


def test_a_state_sent_again_feeds_the_watchdog_and_is_not_answered_again():
    """A simulator holding its clock at state 0 until every agent answered sends it again every tick:
    the odometry is alive, so the agent does not stop on it; the state stays answered."""
    r = Responder(lockstep=False, period_s=0.05)
    r.own_state(0, 0.0, [0.0, 0.0, 0.0])
    r.answered(0.01)
    for k in range(1, 40):
        assert r.classify(0, [0.0, 0.0, 0.0]) == Responder.REPEAT
        r.repeated(0.05 * k)
        assert not r.odometry_stale(0.05 * k + 0.01, 0.5)
    assert r.pending_ns is None
    assert r.odometry_stale(1.95 + 0.6, 0.5)  # and once they stop, the watchdog fires as before


def test_realtime_force_answers_without_waiting_and_only_a_pending_state():
    r = Responder(lockstep=False, period_s=0.05)
    peers = _table({"b": 0})
    r.force()  # nothing pending: nothing forced
    r.own_state(0, 0.0)
    r.answered(0.0)
    r.own_state(50, 0.05)
    assert not r.ready(peers)  # b has no state of stamp 50
    r.force()  # too old to act on: the answer is a stop, b's state cannot change it
    assert r.ready(peers)
    r.answered(0.06)
    assert r.own_state(100, 0.1) and r.pending_ns == 100  # forcing ends with the answer: a new state is new


def _snapshot_case():
    from furniture_dsm.scenario import scenario_from_dict
    from furniture_sim.simulator import Simulation

    agents = [dict(name=f"b{i}", shape="rectangle", length=2.0, width=1.0, margin=0.9, priority=1.0 + i,
                   start=[3.0 * i, 0.3 * i, 0.4 * i], goal=[6.0 - 3.0 * i, 4.0, 0.0]) for i in range(3)]
    agents.append(dict(name="c", shape="circle", radius=0.3, margin=0.4, start=[4.0, 3.0, 0.0],
                       goal=[0.0, 3.0, 0.0]))
    sim = Simulation(scenario_from_dict(dict(agents=agents)), load_params())
    sim.twist = np.array([[0.2, 0.1, 0.05], [-0.3, 0.0, 0.0], [0.0, 0.4, -0.2], [0.5, 0.0, 0.0]])
    return sim


@pytest.mark.parametrize("index", range(4))
def test_decide_is_the_in_process_controller(index):
    """One agent with its neighbours as a table gives the swarm-wide call's command for it."""
    sim = _snapshot_case()
    expected = sim.commands().twist[index]
    spec = sim.scenario.agents[index]
    f = spec.footprint
    values = {"name": spec.name, "shape": f.kind, "margin": f.margin, "priority": spec.priority,
              "goal": list(spec.goal), "control_points": [v for p in f.control_points for v in p]}
    values.update({"radius": f.radius} if f.kind == "circle" else {"length": f.length, "width": f.width})
    cfg = agent_config(values, sim.params)
    peers = PeerTable()
    for j, other in enumerate(sim.scenario.agents):
        if j != index:
            peers.describe(other.name, other.footprint, other.priority)
            peers.observe(other.name, 0, sim.pose[j], sim.twist[j])
    d = decide(cfg, sim.pose[index], spec.goal, peers, own_bodies(cfg, sim.pose[index]))
    np.testing.assert_allclose(d.twist_body, map_to_body_twist(expected, sim.pose[index, 2]), rtol=0, atol=1e-12)
    assert d.neighbours == tuple(sorted(a.name for j, a in enumerate(sim.scenario.agents) if j != index))


def test_decide_is_finite_and_bounded_anywhere():
    cfg = agent_config({"name": "bed1", "goal": [5.0, 0.0, 0.0]})
    lim = cfg.params.limits
    rng = np.random.default_rng(7)
    for _ in range(300):
        peers = PeerTable()
        for j in range(int(rng.integers(0, 4))):
            peers.describe(f"p{j}", BED if j % 2 else Circle(0.3, 0.5), float(rng.uniform(0.1, 10)))
            peers.observe(f"p{j}", 0, rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3))
        pose = rng.uniform(-2, 2, 3)
        goal = pose + rng.normal(0, 1e-9, 3) if rng.random() < 0.1 else rng.uniform(-5, 5, 3)
        v = decide(cfg, pose, goal, peers).twist_body
        assert np.all(np.isfinite(v))
        assert math.hypot(v[0], v[1]) <= lim.max_linear_speed * (1 + 1e-12)
        assert abs(v[2]) <= lim.max_angular_speed


# -- bad input, stale neighbours, urgency (docs/reliability.md) ---------------------------------------


def test_peer_priority_may_change_but_its_footprint_may_not():
    t = PeerTable()
    assert t.describe("b", BED, 1.0)
    assert not t.describe("b", BED, 1.0)
    assert t.describe("b", BED, 5.0)  # yield-hdsm raises it: accepted
    t.observe("b", 0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(t.bodies()[1].priority, [5.0])
    with pytest.raises(ConfigError, match=r"^/b/description: footprint: changed from rectangle 2 x 1 m"):
        t.describe("b", Rectangle(2.0, 1.0, 0.1), 5.0, "/b/description")
    assert t.get("b").footprint == BED and t.get("b").priority == 5.0  # the known description is kept
    assert t.forget("b") and t.describe("b", Circle(0.3, 0.2), 1.0)  # a new body after it left


def test_peer_older_state_is_ignored():
    t = PeerTable()
    t.describe("b", BED, 1.0)
    assert t.observe("b", 100, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert not t.observe("b", 50, [9.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert t.get("b").stamp_ns == 100 and t.get("b").pose[0] == 1.0


@pytest.mark.parametrize("age_s, speed, growth", [
    (0.1, 0.0, 0.0),      # within stale_after_s: current, as received
    (0.5, 0.0, 0.5),      # stale: assumed speed 1 m/s
    (0.5, 1.5, 0.75),     # it was faster than that: its own speed
    (3.0, 0.0, 1.0),      # bounded by stale_margin_max_m
])
def test_stale_neighbour_margin_grows_with_its_age(age_s, speed, growth):
    t = PeerTable(stale_after_s=0.2, stale_speed_m_s=1.0, stale_margin_max_m=1.0)
    t.describe("b", BED, 1.0)
    t.describe("c", Circle(0.3, 0.4), 1.0)
    now = 10_000_000_000
    t.observe("b", now - int(age_s * 1e9), [2.0, 1.0, 0.3], [speed, 0.0, 0.2])
    t.observe("c", now, [5.0, 0.0, 0.0], [0.1, 0.0, 0.0])
    names, bodies = t.bodies(now)
    assert names == ["b", "c"]
    assert bodies.margin[0] == pytest.approx(0.9 + growth)
    assert bodies.margin[1] == 0.4
    np.testing.assert_array_equal(bodies.pose[0], [2.0, 1.0, 0.3])  # at its last known pose
    if growth:
        assert t.stale == {"b": pytest.approx(growth)}
        np.testing.assert_array_equal(bodies.twist[0], 0.0)  # and no longer extrapolated
    else:
        assert t.stale == {}
        assert bodies.twist[0, 0] == speed
    assert t.bodies()[1].margin[0] == 0.9  # without a time: no staleness


def test_warning_throttle_one_per_key_per_period():
    w = WarningThrottle(5.0)
    assert w("odom: pose", 0.0) == 0
    assert w("odom: pose", 1.0) is None and w("odom: pose", 4.9) is None
    assert w("description: format", 2.0) == 0  # another kind is not held back
    assert w("odom: pose", 5.0) == 2  # the two held back are counted


def _urgency(enabled=True, base=2.0):
    params = load_params()
    return UrgencyTracker(base, params, True, enabled), params.urgency


def test_urgency_rises_while_stalled_and_resets_on_a_new_goal():
    from furniture_dsm.law.urgency import effective_priority, initial_progress, update_progress

    tracker, up = _urgency()
    goal = [10.0, 0.0, 0.0]
    reference = initial_progress(1)
    dt = 0.05
    for k in range(200):  # 10 s without moving
        assert tracker.priority == pytest.approx(float(effective_priority([2.0], reference, up)[0]))
        tracker.update(int(round(k * dt * 1e9)), [0.0, 0.0, 0.0], goal)
        reference = update_progress(reference, [10.0], [False], 0.0 if k == 0 else dt, up)
    assert tracker.priority == pytest.approx(2.0 * up.max_priority_factor)
    tracker.reset()
    assert tracker.priority == 2.0


def test_urgency_counts_skipped_states_with_their_time_and_never_rises_at_the_goal():
    tracker, up = _urgency()
    tracker.update(0, [0.0, 0.0, 0.0], [10.0, 0.0, 0.0])
    tracker.update(int((up.stall_delay_s + up.ramp_s) * 1e9), [0.0, 0.0, 0.0], [10.0, 0.0, 0.0])
    assert tracker.priority == pytest.approx(2.0 * up.max_priority_factor)
    at_goal, _ = _urgency()
    for k in range(200):
        at_goal.update(k * 50_000_000, [1.0, 2.0, math.pi + 0.05], [1.0, 2.0, 0.0])  # pi-symmetric: arrived
    assert at_goal.converged([1.0, 2.0, math.pi + 0.05], [1.0, 2.0, 0.0])
    assert at_goal.priority == 2.0
    off, _ = _urgency(enabled=False)
    for k in range(200):
        off.update(k * 50_000_000, [0.0, 0.0, 0.0], [10.0, 0.0, 0.0])
    assert off.priority == 2.0


def test_yield_hdsm_agents_track_urgency_others_do_not():
    assert agent_config({"name": "b", "law": "yield-hdsm"}).urgency
    assert not agent_config({"name": "b", "law": "safe-hdsm"}).urgency


@pytest.mark.parametrize("values, field", [
    ({"stale_after_s": 0.0}, "stale_after_s"),
    ({"stale_margin_max_m": -0.1}, "stale_margin_max_m"),
    ({"source_timeout_s": 0.0}, "source_timeout_s"),
])
def test_invalid_stale_parameters(values, field):
    with pytest.raises(ConfigError) as err:
        agent_config({"name": "bed1", **values})
    assert err.value.field == field


def _lagging_by_definition(t: PeerTable, stamp, since):
    out = []
    for name in t.names():
        p = t.get(name)
        if p.footprint is None or (p.stamp_ns is not None and p.stamp_ns >= stamp):
            continue
        if since is not None and (p.stamp_ns is None or p.stamp_ns < since):
            continue
        out.append(name)
    return out


def test_lagging_kept_up_to_date_equals_its_definition():
    """lagging/any_lagging answer from a set kept up to date by observe/describe/forget: after any
    sequence of those (and clear_state, rewind), the answer is the definition's (random sequences, 2000
    operations)."""
    rng = np.random.default_rng(7)
    t = PeerTable()
    names = ["a", "b", "c", "d", "e"]
    question = (0, None)
    for _ in range(2000):
        op, name = rng.integers(7), names[rng.integers(len(names))]
        if op == 0:
            t.describe(name, BED, 1.0)
        elif op == 1:
            t.observe(name, int(rng.integers(0, 8)) * 50, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        elif op == 2:
            t.forget(name)
        elif op == 3:
            stamp = int(rng.integers(0, 8)) * 50
            question = (stamp, None if rng.integers(2) else int(rng.integers(0, 8)) * 50)
        elif op == 5:
            t.clear_state(name)
        elif op == 6:
            t.rewind(int(rng.integers(0, 8)) * 50)
        expected = _lagging_by_definition(t, *question)
        if op == 4:  # between questions: what the agent drains on a retry, kept up to date
            assert t.last_lagging(question[0]) in (None, expected)
            assert t.last_lagging(question[0] + 1) is None
        assert sorted(t.lagging(*question)) == expected
        assert t.any_lagging(*question) == bool(expected)
        assert t.last_lagging(question[0]) == expected


NS = 1_000_000_000


def test_peer_clock_that_goes_back_by_more_than_a_period_is_taken():
    """A restarted simulator's first states are older than the old run's last: taken, not frozen out."""
    t = PeerTable(rewind_after_s=0.05)
    t.describe("b", BED, 1.0)
    assert t.observe("b", 30 * NS, [5.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert not t.observe("b", 30 * NS - 50_000_000, [9.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # one period: reordered
    assert t.observe("b", 0, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # 30 s back: a new run
    assert t.get("b").stamp_ns == 0 and t.get("b").pose[0] == 1.0 and t.rewinds == {"b": 1}


def test_peer_states_of_an_old_clock_are_forgotten_on_a_rewind():
    t = PeerTable()
    for n in ("a", "b", "c"):
        t.describe(n, BED, 1.0)
    t.observe("a", 30 * NS, [1.0, 0.0, 0.0], [0.0] * 3)
    t.observe("b", 0, [2.0, 0.0, 0.0], [0.0] * 3)  # already from the new run
    assert t.rewind(0) == ["a"]
    assert t.get("a").pose is None and t.get("a").footprint == BED and t.get("b").pose[0] == 2.0
    assert t.bodies(0)[0] == ["b"]
    t.clear_state("b")
    assert t.bodies(0)[0] == []


@pytest.mark.parametrize("stamp_ns, pose, kind", [
    (2 * NS + 50_000_000, [0.0, 0.0, 0.0], Responder.NEW),
    (2 * NS, [1.0, 0.0, 0.0], Responder.REPEAT),      # the answered state again: a republished one
    (2 * NS, [1.5, 0.0, 0.0], Responder.REWIND),      # the same stamp elsewhere: another run
    (2 * NS - 50_000_000, [1.0, 0.0, 0.0], Responder.OLD),   # one period older: reordered, dropped
    (0, [0.0, 0.0, 0.0], Responder.REWIND),           # the clock went back: a restart
])
def test_responder_classifies_states_against_the_last_answer(stamp_ns, pose, kind):
    r = Responder(lockstep=True, period_s=0.05)
    assert r.classify(0, [0.0, 0.0, 0.0]) == Responder.NEW  # nothing answered yet
    assert r.own_state(2 * NS, 0.0, [1.0, 0.0, 0.0]) and r.ready(PeerTable())
    r.answered(0.01)
    assert r.classify(stamp_ns, pose) == kind


def test_responder_reset_takes_the_next_state_as_the_first():
    r = Responder(lockstep=True, period_s=0.05)
    r.own_state(30 * NS, 0.0, [1.0, 0.0, 0.0])
    r.answered(0.0)
    assert not r.own_state(0, 1.0, [0.0, 0.0, 0.0])  # an old clock's state is not answered ...
    r.reset()
    assert r.last_answered_ns is None and r.own_state(0, 1.0, [0.0, 0.0, 0.0])  # ... until the reset
    assert r.ready(PeerTable()) and r.answered(1.0) == 0


def test_agent_core_still_exports_every_name_it_held_before_the_split():
    """agent/core.py was split by concept (issue 24); older imports from it get the same objects."""
    import importlib

    import furniture_dsm.agent.core as core

    homes = {"config": ["AGENT_PARAMETERS", "AgentConfig", "agent_config", "scenario_defaults",
                        "DESCRIPTION_MIN_PERIOD_S", "NAME_PATTERN_TEXT", "NS_PER_S", "SOURCE", "_state_source"],
             "neighbours": ["Peer", "PeerTable"], "responder": ["Responder"], "progress": ["UrgencyTracker"],
             "throttle": ["WarningThrottle"], "latency": ["LatencyClock", "CommandHistory"],
             "decision": ["Decision", "own_bodies", "predict", "latency_compensated", "too_late", "decide"]}
    for module, names in homes.items():
        home = importlib.import_module(f"furniture_dsm.agent.{module}")
        for name in names:
            assert getattr(core, name) is getattr(home, name), (module, name)
    assert sorted(core.__all__) == sorted(n for names in homes.values() for n in names
                                          if n not in ("NS_PER_S", "SOURCE", "_state_source", "own_bodies"))


def test_each_per_agent_field_is_declared_once():
    """Issue 24: margin had four declarations with three defaults (required in scenarios, none in the shapes'
    spec, 0.0 in the Shape dataclass, 0.9 for the agent node), priority two, and AgentConfig repeated the
    specs' defaults. Now one Spec each, shared by the agent's parameters and the scenario's fields (which
    only make margin required: a scene gives every body field), no default in the dataclasses."""
    import dataclasses

    from furniture_dsm.agent.config import AGENT_PARAMETERS, AgentConfig
    from furniture_dsm.law import Circle, Rectangle
    from furniture_dsm.law.bodies import PRIORITY_SPEC
    from furniture_dsm.law.shapes.base import MARGIN_SPEC
    from furniture_dsm.scenario import AGENT_FIELDS, AgentSpec

    agent = {s.name: s for s in AGENT_PARAMETERS}
    scene = {s.name: s for s in AGENT_FIELDS}
    assert agent["margin"] is MARGIN_SPEC and agent["priority"] is PRIORITY_SPEC
    assert scene["priority"] is PRIORITY_SPEC
    assert scene["margin"] == dataclasses.replace(MARGIN_SPEC, default=None)
    assert AgentSpec.__dataclass_fields__["priority"].default == PRIORITY_SPEC.default
    for cls in (Rectangle, Circle):
        assert cls.__dataclass_fields__["margin"].default is dataclasses.MISSING
    assert all(f.default is dataclasses.MISSING for f in dataclasses.fields(AgentConfig))


# -- the neighbour table's array path (observe_ward) is the per-neighbour path ---------------------------------

_WARD = [f"b{i}" for i in range(6)]


def _state(t: PeerTable, name: str):
    p = t.get(name)
    return None if p is None else (p.footprint, p.priority, p.stamp_ns,
                                   None if p.pose is None else p.pose.tolist(),
                                   None if p.twist is None else p.twist.tolist(), p.sends_states, p.seen_state)


@given(ops=st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5), st.integers(0, 8), st.integers(0, 3)),
                    max_size=60))
def test_one_ward_state_recorded_in_array_operations_equals_one_observe_per_neighbour(ops):
    """observe_ward (a ward state for every described neighbour, the agent ``b0`` excluded) leaves the
    table as one observe per described neighbour would, whatever came before (descriptions, priority
    changes, forgotten and re-added peers, cleared states, rewinds, reordered stamps), and counts the
    same taken and older states; the snapshot and the lagging answer are the same too."""
    fast, slow = PeerTable(rewind_after_s=0.1), PeerTable(rewind_after_s=0.1)
    for op, who, stamp, extra in ops:
        name = _WARD[who]
        if op == 0:
            for t in (fast, slow):
                t.describe(name, BED if extra % 2 else Circle(0.3, 0.2), 1.0 + extra)
        elif op == 1:
            for t in (fast, slow):
                t.forget(name)
        elif op == 2:
            for t in (fast, slow):
                t.clear_state(name)
        elif op == 3:
            for t in (fast, slow):
                t.rewind(stamp * 50_000_000)
        elif op == 4:
            for t in (fast, slow):
                t.expect_states(name, bool(extra % 2))
        else:
            rng = np.random.default_rng(stamp * 7 + extra)
            stamps = (stamp * 50_000_000 + rng.integers(-3, 3, len(_WARD)) * 50_000_000).clip(0)
            pose, twist = rng.uniform(-5, 5, (len(_WARD), 3)), rng.uniform(-1, 1, (len(_WARD), 3))
            taken, older = fast.observe_ward(tuple(_WARD), stamps, pose, twist, exclude="b0")
            want_taken = want_older = 0
            for i, n in enumerate(_WARD):
                peer = slow.get(n)
                if n == "b0" or peer is None or peer.footprint is None:
                    continue
                if slow.observe(n, int(stamps[i]), pose[i], twist[i]):
                    want_taken += 1
                else:
                    want_older += 1
            assert (taken, older) == (want_taken, want_older)
        assert fast.names() == slow.names()
        assert [_state(fast, n) for n in _WARD] == [_state(slow, n) for n in _WARD]
        assert fast.rewinds == slow.rewinds and fast.stateless() == slow.stateless()
        question = (stamp * 50_000_000, None if extra % 2 else (stamp - 1) * 50_000_000)
        assert sorted(fast.lagging(*question)) == sorted(slow.lagging(*question))
        (fn, fb), (sn, sb) = fast.bodies(stamp * 50_000_000), slow.bodies(stamp * 50_000_000)
        assert fn == sn
        np.testing.assert_array_equal(fb.packed, sb.packed)


def test_a_priority_change_keeps_the_footprints_and_gives_the_snapshot_a_fresh_build_gives():
    """yield-hdsm changes neighbours' priorities all the time: the snapshot's priorities change without
    its footprints being rebuilt, and it equals a table built afresh with the new priorities."""
    t = PeerTable()
    for i, n in enumerate(("a", "b", "c")):
        t.describe(n, BED if i % 2 else Circle(0.3, 0.2), 1.0)
        t.observe(n, 0, [float(i), 1.0, 0.0], [0.1, 0.0, 0.0])
    t.bodies(0)
    static = t._static[2]
    assert t.describe("b", BED, 3.5) and not t.describe("b", BED, 3.5)
    names, bodies = t.bodies(0)
    assert t._static[2] is not static and t._static[2].kernel is static.kernel  # footprints shared, not rebuilt
    fresh = PeerTable()
    for i, n in enumerate(("a", "b", "c")):
        fresh.describe(n, BED if i % 2 else Circle(0.3, 0.2), 3.5 if n == "b" else 1.0)
        fresh.observe(n, 0, [float(i), 1.0, 0.0], [0.1, 0.0, 0.0])
    np.testing.assert_array_equal(bodies.packed, fresh.bodies(0)[1].packed)
    np.testing.assert_array_equal(bodies.priority, [1.0, 3.5, 1.0])


def test_undescribed_lists_the_bodies_that_send_states_without_a_description():
    """A body the ward state holds but nobody described: unknown shape, so the agent holds still
    (ros/agent_answer); a described one, or one that sends no states (a stranger's description), is not."""
    from furniture_dsm.law import Circle

    t = PeerTable()
    assert t.undescribed() == ()
    t.expect_states("b", True)
    t.expect_states("a", True)
    assert t.undescribed() == ("a", "b")
    t.describe("a", Circle(0.3, 0.5), 1.0)
    assert t.undescribed() == ("b",)
    t.expect_states("b", False)  # not in the ward state (any more)
    assert t.undescribed() == ()
    t.expect_states("b", True)
    assert t.undescribed() == ("b",)
    t.forget("b")
    assert t.undescribed() == ()
