"""The agent's decision (agent/decision.py): the compiled common path gives the general path's
command to the last bit, on every kind of snapshot, and hands over to it where it must."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import furniture_dsm.agent.decision as decision
from furniture_dsm.agent.config import agent_config
from furniture_dsm.agent.decision import decide, decide_general, own_bodies
from furniture_dsm.agent.neighbours import PeerTable
from furniture_dsm.law import Circle, Rectangle, load_params
from furniture_dsm.law.params import PerceptionParams
from furniture_dsm.law.walls import Wall

NS = 1_000_000_000
ROOM = [Wall(((-6.0, -4.0), (6.0, -4.0), (6.0, 4.0), (-6.0, 4.0), (-6.0, -4.0)), 0.2, 0.9),
        Wall(((0.0, -4.0), (0.0, -1.0)), 0.2, 0.5)]
LAWS = ("hdsm", "safe-hdsm", "drag-hdsm", "yield-hdsm", "recommended")

finite = st.floats(-4.0, 4.0, allow_nan=False)
shape = st.one_of(st.builds(lambda r, m: Circle(r, m), st.floats(0.1, 0.6), st.floats(0.0, 0.8)),
                  st.builds(lambda a, b, m: Rectangle(max(a, b), min(a, b), m), st.floats(0.4, 2.5),
                            st.floats(0.3, 1.2), st.floats(0.0, 0.9)))
peer = st.tuples(shape, st.floats(0.1, 100.0), st.tuples(finite, finite, finite), st.tuples(finite, finite, finite),
                 st.integers(-100, 400))  # footprint, priority, pose, twist, age (ms; < 0: newer than the own state)


def _table(peers, stamp_ns, stale_after_s=0.2):
    t = PeerTable(stale_after_s=stale_after_s)
    for i, (fp, prio, pose, twist, age_ms) in enumerate(peers):
        t.describe(f"p{i:02d}", fp, prio)
        t.observe(f"p{i:02d}", stamp_ns - age_ms * NS // 1000, pose, twist)
    return t


def _same(a, b):
    np.testing.assert_array_equal(a.twist_body, b.twist_body)
    for f in ("twist", "emergency_stop", "safety_active", "min_gamma", "bad_input"):
        np.testing.assert_array_equal(getattr(a.command, f), getattr(b.command, f), err_msg=f)
    assert tuple(a.neighbours) == tuple(b.neighbours)
    assert a.too_late == b.too_late


@settings(max_examples=200, deadline=None)
@given(peers=st.lists(peer, max_size=6), own=shape, pose=st.tuples(finite, finite, finite),
       goal=st.tuples(finite, finite, finite), law=st.sampled_from(LAWS), walls=st.booleans(),
       stamped=st.booleans(), horizon=st.one_of(st.just(0.0), st.floats(0.0, 0.3), st.floats(0.1, 0.25)),
       predicted=st.one_of(st.none(), st.tuples(finite, finite, finite)), stale_after=st.sampled_from([0.2, 10.0]))
def test_the_compiled_decision_is_the_general_one(peers, own, pose, goal, law, walls, stamped, horizon, predicted,
                                                  stale_after):
    """Random tables (stale neighbours included), footprints, laws, with and without walls, in time,
    late (latency compensated, from a predicted own pose or not) and too late."""
    _both_paths(peers, own, pose, goal, law, walls, 5 * NS if stamped else None, horizon, predicted, stale_after)


@settings(max_examples=100, deadline=None)
@given(peers=st.lists(peer, min_size=1, max_size=6), own=shape, pose=st.tuples(finite, finite, finite),
       goal=st.tuples(finite, finite, finite), law=st.sampled_from(LAWS), walls=st.booleans(),
       horizon=st.floats(0.1, 0.25), predicted=st.one_of(st.none(), st.tuples(finite, finite, finite)))
def test_a_compensated_decision_is_the_general_one(peers, own, pose, goal, law, walls, horizon, predicted):
    """Every neighbour moved to the moment the command takes effect (predict), in the kernel as in numpy."""
    _both_paths(peers, own, pose, goal, law, walls, 5 * NS, horizon, predicted, 10.0)


def _both_paths(peers, own, pose, goal, law, walls, stamp, horizon, predicted, stale_after):
    values = {"name": "me", "law": law, "margin": own.margin, "goal": list(goal)}
    values.update({"shape": "circle", "radius": own.radius} if isinstance(own, Circle)
                  else {"shape": "rectangle", "length": own.length, "width": own.width})
    cfg = agent_config(values, load_params())
    body = own_bodies(cfg, pose)
    args = (cfg, np.array(pose), np.array(goal))
    fast_table, general_table = _table(peers, 5 * NS, stale_after), _table(peers, 5 * NS, stale_after)
    late = (stamp, horizon, None if predicted is None else np.array(predicted))
    fast = decide(*args, fast_table, body, *late, walls=ROOM if walls else None)
    general = decide_general(*args, general_table, body, *late, walls=ROOM if walls else None)
    _same(fast, general)
    assert fast_table.stale == general_table.stale


def test_the_common_path_is_one_compiled_call(monkeypatch):
    """In time or compensated, no stale neighbour: decide never reaches the general path; a stale one,
    a sensing range or a state too late do."""
    cfg = agent_config({"name": "me", "goal": [4.0, 0.0, 0.0]})
    own = own_bodies(cfg, np.zeros(3))
    calls = []
    general = decision.decide_general
    monkeypatch.setattr(decision, "decide_general", lambda *a, **k: calls.append(1) or general(*a, **k))
    fresh = _table([(Rectangle(2.0, 1.0, 0.9), 1.0, (2.5, 1.2, 0.3), (0.1, 0.0, 0.0), 50)], 5 * NS)
    d = decide(cfg, np.zeros(3), cfg.goal, fresh, own, 5 * NS, 0.05)
    assert not calls and d.neighbours == ("p00",) and fresh.stale == {}
    stale = _table([(Rectangle(2.0, 1.0, 0.9), 1.0, (2.5, 1.2, 0.3), (0.1, 0.0, 0.0), 300)], 5 * NS)
    decide(cfg, np.zeros(3), cfg.goal, stale, own, 5 * NS, 0.05)
    assert calls == [1] and set(stale.stale) == {"p00"}
    assert decision.latency_compensated(cfg, 5 * NS, 0.15)  # > latency_threshold_s
    decide(cfg, np.zeros(3), cfg.goal, fresh, own, 5 * NS, 0.15, np.array([0.1, 0.0, 0.0]))
    assert calls == [1]
    decide(cfg, np.zeros(3), cfg.goal, fresh, own, 5 * NS, 0.5)  # too late (> max_latency_s)
    assert len(calls) == 2
    ranged = agent_config({"name": "me", "goal": [4.0, 0.0, 0.0]},
                          dataclasses.replace(load_params(), perception=PerceptionParams(range_m=3.0)))
    decide(ranged, np.zeros(3), ranged.goal, fresh, own_bodies(ranged, np.zeros(3)), 5 * NS, 0.05)
    assert len(calls) == 3


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e9])
def test_a_bad_neighbour_state_stops_on_both_paths(bad):
    cfg = agent_config({"name": "me", "goal": [4.0, 0.0, 0.0]})
    own = own_bodies(cfg, np.zeros(3))
    peers = [(Circle(0.3, 0.5), 1.0, (bad, 1.0, 0.0), (0.0, 0.0, 0.0), 0)]
    fast = decide(cfg, np.zeros(3), cfg.goal, _table(peers, NS), own, NS, 0.0)
    _same(fast, decide_general(cfg, np.zeros(3), cfg.goal, _table(peers, NS), own, NS, 0.0))
    assert fast.command.bad_input[0] and not fast.twist_body.any()
