"""Latency compensation and the too-late stop (docs/latency.md): the pure pieces, and the family.

The family test runs the agents' real decision code in :func:`furniture_sim.latency.delayed_run`:
the realtime simulator's logic with answers that arrive late and seldom, as on an overloaded
machine, on the ward and on random scenes of the paper's family.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.agent.config import agent_config
from furniture_dsm.agent.decision import decide, latency_compensated, own_bodies, predict, too_late
from furniture_dsm.agent.latency import CommandHistory, LatencyClock
from furniture_dsm.agent.neighbours import PeerTable
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Rectangle, advance_poses, body_to_map_twist, load_params
from furniture_sim.generator import random_scenario, scene_config
from furniture_sim.latency import delayed_run
from furniture_sim.simulator import integrate
from furniture_sim.ward import ward_scenario

NS = 1_000_000_000
BED = Rectangle(2.0, 1.0, 0.9)


# -- the kinematics both the simulator and the prediction use ---------------------------------

@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=6, max_size=6), st.floats(0, 1))
def test_advance_poses_is_the_simulator_step(values, dt):
    pose = np.array([values[:3], [0.0, 0.0, 3.0]])
    twist = np.array([values[3:], [1.0, 0.0, 0.5]])
    np.testing.assert_array_equal(advance_poses(pose, twist, dt), integrate(pose, twist, dt))
    per_body = advance_poses(pose, twist, np.array([dt, 0.0]))
    np.testing.assert_array_equal(per_body[0], integrate(pose[:1], twist[:1], dt)[0])
    assert per_body[1, 2] == pytest.approx(3.0)  # not moved, yaw still wrapped
    assert np.all(np.abs(per_body[:, 2]) <= math.pi)


# -- the age of the own state ----------------------------------------------------------------

def test_latency_clock_scales_the_age_by_the_simulated_time_rate():
    clock = LatencyClock()
    assert clock.horizon_s(source_ns=0, now_ns=NS // 2) == pytest.approx(0.5)  # rate 1 until measured
    # the simulator advances 0.05 s of stamps per 0.1 s of wall time: half realtime
    for k in range(30):
        clock.observe(stamp_ns=k * NS // 20, source_ns=k * NS // 10)
    assert clock.rate == pytest.approx(0.5)
    assert clock.horizon_s(source_ns=0, now_ns=NS) == pytest.approx(0.5)
    assert clock.horizon_s(source_ns=NS, now_ns=0) == 0.0  # a clock skew never gives a negative age
    clock.observe(stamp_ns=0, source_ns=0)  # a new run (stamps went back): measured again
    clock.reset()
    assert clock.rate == 1.0


def test_a_state_sent_again_is_no_rate():
    """A simulator holding its clock (its start hold, or a lockstep state sent again) sends the same
    stamp again and again: the wait is not the simulated time's rate (measured over it, the rate fell
    to 0 and every age to 0: no answer was compensated or stopped as too late after the hold)."""
    clock = LatencyClock()
    for k in range(41):  # held 2 s at state 0, sent again every 0.05 s
        clock.observe(stamp_ns=0, source_ns=k * NS // 20)
    assert clock.rate == 1.0
    for k in range(1, 30):  # then realtime
        clock.observe(stamp_ns=k * NS // 20, source_ns=2 * NS + k * NS // 20)
    assert clock.rate == pytest.approx(1.0)
    for k in range(30, 90):  # then half realtime: still measured
        clock.observe(stamp_ns=29 * NS // 20 + (k - 29) * NS // 40, source_ns=2 * NS + k * NS // 20)
    assert clock.rate == pytest.approx(0.5)


def test_command_history_integrates_the_commands_in_effect():
    hist = CommandHistory(keep_s=1.0)
    hist.sent(0, [1.0, 0.0, 0.0])          # in effect from 0 s
    hist.sent(NS // 2, [0.0, 1.0, 0.0])    # from 0.5 s: sideways (body frame; yaw 0 so +y)
    p = hist.predict([0.0, 0.0, 0.0], from_ns=NS // 4, to_ns=NS)
    np.testing.assert_allclose(p, [0.25, 0.5, 0.0])
    # scaled to simulated time and bounded
    np.testing.assert_allclose(hist.predict([0.0, 0.0, 0.0], NS // 4, NS, rate=0.5), [0.125, 0.25, 0.0])
    np.testing.assert_allclose(hist.predict([0.0, 0.0, 0.0], NS // 4, NS, max_s=0.5), [0.25, 0.25, 0.0])
    # a body-frame command turns with the body
    turn = CommandHistory(keep_s=1.0)
    turn.sent(0, [0.0, 0.0, 1.0])
    turn.sent(NS // 2, [1.0, 0.0, 0.0])
    q = turn.predict([0.0, 0.0, 0.0], 0, NS)
    np.testing.assert_allclose(q, [0.5 * math.cos(0.5), 0.5 * math.sin(0.5), 0.5])
    # old commands are forgotten, except the one in effect at the window's start
    hist.sent(3 * NS, [0.0, 0.0, 0.0])
    assert len(hist) == 2
    hist.reset()
    np.testing.assert_array_equal(hist.predict([1.0, 2.0, 0.0], 0, NS), [1.0, 2.0, 0.0])


@settings(max_examples=60, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-math.pi, math.pi), st.floats(0, 1), st.floats(0.1, 1),
       st.integers(0, 4))
def test_one_straight_command_is_the_simulator_step_over_the_same_time(vx, vy, yaw, rate, span_s, pieces):
    """However the interval is cut into commands, a straight command predicts what the simulator's
    Euler step (advance_poses) gives over the same simulated time."""
    hist = CommandHistory(keep_s=5.0)
    for k in range(pieces + 1):  # the same command sent again and again
        hist.sent(int(k * span_s / (pieces + 1) * NS), [vx, vy, 0.0])
    pose = np.array([1.0, -2.0, yaw])
    got = hist.predict(pose, 0, int(span_s * NS), rate)
    want = advance_poses(pose[None], body_to_map_twist([vx, vy, 0.0], yaw)[None], span_s * rate)[0]
    np.testing.assert_allclose(got, want, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 400), st.floats(-1, 1), st.floats(-1, 1), st.floats(-2, 2)), min_size=1,
                max_size=40),
       st.floats(-math.pi, math.pi), st.integers(-100, 500), st.integers(0, 600), st.floats(0.0, 1.0),
       st.floats(0.05, 2.0))
def test_the_compiled_prediction_is_the_simulator_steps_of_each_command(sent, yaw, from_ms, span_ms, rate, keep_s):
    """Any history (commands at any times, forgotten past keep_s), any interval: the compiled
    prediction is advance_poses of each command in effect, rotated to the yaw reached."""
    hist = CommandHistory(keep_s=keep_s)
    kept: list = []
    t = 0
    for gap_ms, vx, vy, w in sent:
        t += gap_ms * NS // 1000
        hist.sent(t, [vx, vy, w])
        kept.append((t, np.array([vx, vy, w])))
        while len(kept) > 1 and kept[1][0] <= t - hist.keep_ns:
            kept.pop(0)
    assert len(hist) == len(kept)
    from_ns, to_ns = from_ms * NS // 1000, (from_ms + span_ms) * NS // 1000
    want = np.array([[1.0, -2.0, yaw]])
    for k, (start, twist) in enumerate(kept):
        end = min(kept[k + 1][0] if k + 1 < len(kept) else to_ns, to_ns)
        start = max(start, from_ns)
        if end > start:
            want = advance_poses(want, body_to_map_twist(twist, want[0, 2]).reshape(1, 3), (end - start) / NS * rate)
    np.testing.assert_allclose(hist.predict([1.0, -2.0, yaw], from_ns, to_ns, rate), want[0], rtol=0, atol=1e-12)


# -- the decision ------------------------------------------------------------------------------

def _table(stamp_ns: int, pose, twist) -> PeerTable:
    table = PeerTable(stale_after_s=0.2)
    table.describe("other", BED, 1.0)
    table.observe("other", stamp_ns, pose, twist)
    return table


def test_predict_moves_each_neighbour_from_its_own_stamp_and_grows_its_margin():
    cfg = agent_config({"name": "bed1"})
    table = PeerTable()
    for name, stamp in (("a", 0), ("b", NS // 10), ("c", NS)):
        table.describe(name, BED, 1.0)
        table.observe(name, stamp, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    names, bodies = table.bodies()
    moved = predict(cfg, bodies, table.stamps_ns(names), stamp_ns=0, horizon_s=0.2)
    np.testing.assert_allclose(moved.pose[:, 0], [0.2, 0.1, 0.0])  # c is newer than the target: not moved back
    np.testing.assert_allclose(moved.margin - bodies.margin, cfg.latency_margin_speed_m_s * np.array([0.2, 0.1, 0.0]))
    capped = predict(cfg, bodies, table.stamps_ns(names), stamp_ns=0, horizon_s=5.0)
    assert capped.pose[0, 0] == pytest.approx(cfg.max_latency_s)


def test_decide_compensates_only_between_the_threshold_and_the_maximum():
    cfg = agent_config({"name": "bed1", "goal": [5.0, 0.0, 0.0]})
    stamp = 10 * NS
    table = _table(stamp, [3.0, 1.6, 0.0], [0.0, -0.8, 0.0])  # crossing the path
    own = own_bodies(cfg, np.zeros(3))
    plain = decide(cfg, np.zeros(3), cfg.goal, table, own, stamp)
    below = decide(cfg, np.zeros(3), cfg.goal, table, own, stamp, cfg.latency_threshold_s / 2, [0.05, 0.0, 0.0])
    np.testing.assert_array_equal(below.twist_body, plain.twist_body)  # the paper's law, bit for bit
    assert not latency_compensated(cfg, stamp, cfg.latency_threshold_s / 2)
    h = 0.2
    assert latency_compensated(cfg, stamp, h) and not too_late(cfg, h)
    late = decide(cfg, np.zeros(3), cfg.goal, table, own, stamp, h, [0.2, 0.0, 0.0])
    assert not late.too_late and not np.allclose(late.twist_body, plain.twist_body)
    # the same as deciding by hand at the predicted poses with the grown margin
    names, bodies = table.bodies(stamp)
    by_hand = _table(stamp, [3.0, 1.6 - 0.8 * h, 0.0], [0.0, -0.8, 0.0])
    grown = Rectangle(2.0, 1.0, 0.9 + cfg.latency_margin_speed_m_s * h)
    by_hand.describe("other", grown, 1.0, replace=True)
    expected = decide(cfg, [0.2, 0.0, 0.0], cfg.goal, by_hand, own, stamp)
    np.testing.assert_allclose(late.twist_body, expected.twist_body, atol=1e-12)
    off = agent_config({"name": "bed1", "goal": [5.0, 0.0, 0.0], "latency_compensation": False})
    np.testing.assert_array_equal(decide(off, np.zeros(3), off.goal, table, own, stamp, h).twist_body,
                                  plain.twist_body)


def test_a_state_too_old_is_answered_with_zero():
    cfg = agent_config({"name": "bed1", "goal": [5.0, 0.0, 0.0]})
    table = _table(0, [8.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    d = decide(cfg, np.zeros(3), cfg.goal, table, None, 0, cfg.max_latency_s + 0.01)
    assert d.too_late and np.array_equal(d.twist_body, np.zeros(3)) and d.neighbours == ("other",)
    assert not decide(cfg, np.zeros(3), cfg.goal, table, None, 0, cfg.max_latency_s).too_late
    lockstep = agent_config({"name": "bed1", "goal": [5.0, 0.0, 0.0], "lockstep": True})
    assert not too_late(lockstep, 10.0) and not latency_compensated(lockstep, 0, 0.2)  # lockstep has no delay


@pytest.mark.parametrize("values, field", [
    ({"max_latency_s": 0.0}, "max_latency_s"),
    ({"latency_threshold_s": -0.1}, "latency_threshold_s"),
    ({"latency_margin_speed_m_s": -1.0}, "latency_margin_speed_m_s"),
    ({"latency_compensation": "yes"}, "latency_compensation"),
])
def test_invalid_latency_parameters(values, field):
    with pytest.raises(ConfigError) as err:
        agent_config({"name": "bed1", **values})
    assert f"parameter: {field}:" in str(err.value)


# -- the family ---------------------------------------------------------------------------------

FAMILY_DELAY_STEPS = 5     # 0.25 s at 20 Hz (less 0.1 ms): beyond the threshold, within max_latency_s
FAMILY_ANSWER_EVERY = 5    # one state in five answered (as seen on 2 cores with 25 agents per process)


def _family():
    paper = scene_config("paper")
    return [ward_scenario(20, law="recommended", max_steps=700)] + [
        random_scenario(11, 8, i, paper, law="recommended") for i in range(12)]


@pytest.fixture(scope="module")
def family_runs():
    params = load_params()
    out = []
    for sc in _family():
        late = delayed_run(sc, params, delay_steps=FAMILY_DELAY_STEPS, answer_every=FAMILY_ANSWER_EVERY,
                           compensate=False)
        comp = delayed_run(sc, params, delay_steps=FAMILY_DELAY_STEPS, answer_every=FAMILY_ANSWER_EVERY,
                           compensate=True)
        out.append((late, comp))
    return out


@pytest.mark.long  # a family of whole runs (20 s, shared with the next test)
def test_late_answers_make_beds_overlap_without_compensation(family_runs):
    """The failure compensation removes is real on this family (so the next test can fail)."""
    assert sum(late.overlapping_pairs > 0 for late, _ in family_runs) >= 3


@pytest.mark.long
def test_compensation_keeps_every_scene_of_the_family_clear(family_runs):
    for late, comp in family_runs:
        assert comp.compensated == comp.decisions > 0
        assert comp.overlapping_pairs == 0, comp.min_clearance
    assert sum(c.converged for _, c in family_runs) >= sum(lt.converged for lt, _ in family_runs) - 1


def test_states_older_than_max_latency_stop_the_beds():
    params = load_params()
    sc = ward_scenario(10, law="recommended", max_steps=200)
    cfg = agent_config({"name": "bed1"})
    delay = int(math.ceil(cfg.max_latency_s / sc.dt)) + 2
    run = delayed_run(sc, params, delay_steps=delay, answer_every=1)
    assert run.compensated == 0 and run.overlapping_pairs == 0
    assert np.all(run.trajectory.twist == 0.0)  # every command zero: nobody moved
