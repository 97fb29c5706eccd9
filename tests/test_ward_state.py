"""Shared perception (issue 23): the ward state, one message per tick (furniture_dsm.ros.ward_state), its
relay for robots with their own localisation (furniture_dsm.ros.ward_relay), and its integrity."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from rclpy.serialization import deserialize_message, serialize_message

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import load_params
from furniture_dsm.ros.ward_state import WARD_STATE_TOPIC, ward_state_arrays, ward_state_from_cdr, ward_state_msg
from furniture_msgs.msg import WardState

INPUTS = load_params().inputs

finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(n=st.integers(0, 40), data=st.data())
def test_a_ward_state_reads_back_exactly(n, data):
    """float64 values go out and come back bit for bit (the lockstep ROS run equals the in-process run to
    1e-9 m): the struct of arrays is read back as arrays."""
    pose = data.draw(hnp.arrays(float, (n, 3), elements=st.floats(-100, 100)))
    twist = data.draw(hnp.arrays(float, (n, 3), elements=st.floats(-0.5, 0.5)))
    stamps = data.draw(hnp.arrays(np.int64, (n,), elements=st.integers(0, 2**62)))
    names = [f"b{i}" for i in range(n)]
    msg = deserialize_message(serialize_message(ward_state_msg(123, 7, names, stamps, pose, twist)), WardState)
    got = ward_state_arrays(msg, INPUTS)
    assert (got.tick, got.stamp_ns, got.names) == (7, 123, tuple(names))
    assert np.array_equal(got.pose, pose) and np.array_equal(got.twist, twist)
    assert np.array_equal(got.stamps_ns, stamps) and got.dropped == ()


def test_a_body_outside_the_laws_bounds_is_dropped_alone_with_its_name_and_field():
    pose = np.array([[0.0, 0.0, 0.0], [2e4, 0.0, 0.0], [1.0, 1.0, np.nan], [3.0, 0.0, 0.0]])
    twist = np.zeros((4, 3))
    twist[3, 0] = 80.0
    msg = ward_state_msg(0, 0, ["a", "far", "nan", "fast"], np.zeros(4), pose, twist)
    got = ward_state_arrays(msg, INPUTS)
    assert got.names == ("a",) and got.pose.shape == (1, 3)
    assert [(n, e.field) for n, e in got.dropped] == [("far", "far.position"), ("nan", "nan.yaw"),
                                                       ("fast", "fast.twist")]
    assert str(got.dropped[0][1]).startswith("/ward/state: far.position: (20000, 0) m is beyond params.inputs")


@pytest.mark.parametrize("change, field", [
    (lambda m: setattr(m.header, "frame_id", "odom"), "header.frame_id"),
    (lambda m: setattr(m, "names", ["a", "a"]), "names"),
    (lambda m: setattr(m, "names", ["a", "bad name"]), "names"),
    (lambda m: setattr(m, "vy", [0.0]), "vy"),
    (lambda m: setattr(m, "stamps_ns", [0, 0, 0]), "stamps_ns"),
])
def test_a_malformed_ward_state_is_one_line_naming_the_field(change, field):
    msg = ward_state_msg(0, 0, ["a", "b"], np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)))
    change(msg)
    with pytest.raises(ConfigError) as err:
        ward_state_arrays(msg, INPUTS)
    assert err.value.field == field and "\n" not in str(err.value)


def _same(a, b) -> bool:
    return ((a.tick, a.stamp_ns, a.names) == (b.tick, b.stamp_ns, b.names)
            and np.array_equal(a.pose, b.pose, equal_nan=True) and np.array_equal(a.twist, b.twist, equal_nan=True)
            and np.array_equal(a.stamps_ns, b.stamps_ns)
            and [(n, str(e)) for n, e in a.dropped] == [(n, str(e)) for n, e in b.dropped])


name = st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,12}", fullmatch=True)
value = st.floats(allow_nan=True, allow_infinity=True)


@given(names=st.lists(name, max_size=30, unique=True), data=st.data(), frame=st.sampled_from(["map", "", "odom", "é"]))
def test_the_bytes_reader_is_rclpy_s_deserialization_to_the_bit(names, data, frame):
    """The agents read the ward state from its CDR bytes (furniture_dsm.ros.cdr.ward_state_fields): the same
    snapshot, the same dropped bodies and the same errors as through rclpy's message object, whatever the
    values (NaN, inf, beyond the law's bounds), the names and the frame."""
    n = len(names)
    pose = data.draw(hnp.arrays(float, (n, 3), elements=value))
    twist = data.draw(hnp.arrays(float, (n, 3), elements=value))
    stamps = data.draw(hnp.arrays(np.int64, (n,), elements=st.integers(-2**63, 2**63 - 1)))
    msg = ward_state_msg(data.draw(st.integers(0, 2**62)), data.draw(st.integers(0, 2**64 - 1)), names, stamps,
                         pose, twist)
    msg.header.frame_id = frame
    if data.draw(st.booleans()) and n:  # arrays of unequal length
        msg.vy = msg.vy[:-1]
    raw = serialize_message(msg)
    try:
        want = ward_state_arrays(deserialize_message(raw, WardState), INPUTS)
    except ConfigError as exc:
        with pytest.raises(ConfigError) as err:
            ward_state_from_cdr(raw, INPUTS)
        assert str(err.value) == str(exc)
    else:
        assert _same(ward_state_from_cdr(raw, INPUTS), want)


@given(st.data())
def test_truncated_or_garbled_bytes_are_one_malformed_line(data):
    msg = ward_state_msg(5, 3, ["a", "b", "c"], np.arange(3), np.ones((3, 3)), np.zeros((3, 3)))
    raw = bytearray(serialize_message(msg))
    cut = data.draw(st.integers(5, len(raw) - 1))
    garbled = bytes(raw[:cut]) if data.draw(st.booleans()) else bytes(
        b ^ data.draw(st.integers(0, 255)) if i >= 4 and data.draw(st.booleans()) else b for i, b in enumerate(raw))
    try:
        ward_state_from_cdr(garbled, INPUTS)
    except ConfigError as err:
        assert "\n" not in str(err) and str(err).startswith("/ward/state: ")


# -- over ROS ----------------------------------------------------------------------------------------------


def test_the_simulator_publishes_one_ward_state_per_tick_and_agents_subscribe_no_neighbour_odometry(ros, three_beds):
    """Lockstep three_beds: one /ward/state per step (every body, the step's stamp and tick), recorded in
    the bag; no agent subscribes to another body's odometry (N subscriptions of odometry, not N x N)."""
    from ros_helpers import start_run

    got = []
    probe = ros.node("listener")
    from furniture_dsm.ros.qos import ODOM_SUBSCRIPTION_QOS
    probe.create_subscription(WardState, WARD_STATE_TOPIC, lambda m: got.append(ward_state_arrays(m, INPUTS)),
                              ODOM_SUBSCRIPTION_QOS)
    sim, agents = start_run(ros, three_beds)
    assert ros.spin_until(lambda: sim.started_s is not None, 60.0), sim.not_ready()
    for name in ("bed1", "bed2", "bed3"):
        assert sim._odom_pub[name].get_subscription_count() == 1  # its own agent's alone
    assert ros.spin_until(lambda: sim.done is not None, 60.0)
    assert sim.done == "converged"
    rows = sim.run.rows
    assert sim.published["ward_state"] >= rows
    traj = sim.run.trajectory()
    ticks = {w.tick: w for w in got}
    for k in (0, rows // 2, rows - 1):
        w = ticks[k]
        assert w.names == ("bed1", "bed2", "bed3") and np.array_equal(w.pose, traj.pose[k])
        assert np.all(w.stamps_ns == w.stamp_ns)
    for a in agents.values():
        assert a.stats["ward_states"] >= rows and a.stats["foreign"] == {}


@pytest.mark.long
def test_a_relay_of_the_robots_own_odometry_feeds_the_agents_and_the_ward_converges(repo_root, ros_domain,
                                                                                      three_beds, tmp_path):
    """Robots with their own localisation: the simulator publishes no ward state (standing in for the
    robots' drivers, only their /<name>/odom), ward_relay gathers it into /ward/state, and the agents
    (state_source:=/ward_relay, odom_source:=/furniture_sim) converge as in the normal run, no overlap."""
    from furniture_sim.bag import read_bag
    from furniture_sim.metrics import compute_metrics
    from furniture_sim.replay import trajectory_from_bag
    from ros_helpers import NodeProcess, plan_agents

    params = tmp_path / "agents.yaml"
    names = plan_agents(three_beds, params)
    extra = {"state_source": "/ward_relay", "odom_source": "/furniture_sim"}
    bag = tmp_path / "bag"
    with NodeProcess("furniture_dsm.ros.ward_relay", {"scenario": "three_beds"}) as relay, \
            NodeProcess("furniture_sim.node.sim_node", {"scenario": three_beds, "mode": "realtime", "bag": bag,
                                                        "ward_state": False, "startup_timeout_s": 60.0}) as sim:
        agents = [NodeProcess("furniture_dsm.ros.agent_node", {"name": n, **extra}, ["--params-file", str(params)])
                  for n in names]
        try:
            status = sim.wait(120.0)
        finally:
            for a in agents:
                a.stop()
        relay_log = relay.log(200)
    assert status == 0, sim.log()
    assert "converged=3/3" in sim.log(200), sim.log()
    m = compute_metrics(trajectory_from_bag(bag), load_params())
    assert m.min_clearance > 0.0 and not m.virtual_collision
    assert "relaying 3 bodies' odometry" in relay_log
    assert not any(msg.topic == WARD_STATE_TOPIC for msg in read_bag(bag))  # the simulator sent none


@pytest.mark.long
def test_a_spoofed_ward_state_is_ignored_named_counted_and_every_bed_arrives(repo_root, ros_domain, three_beds,
                                                                            tmp_path):
    """An outside node publishes its own /ward/state from before the start, placing bed2 at (50, 50) (every
    agent believing it would lose bed2 and drive into it): each agent takes the ward state only from its
    state source (the simulator's publisher), so the spoofer's are ignored and counted by every agent
    (summary, /diagnostics), the simulator names the foreign publisher, every bed arrives, no overlap."""
    from furniture_sim.metrics import compute_metrics
    from furniture_sim.replay import trajectory_from_bag
    from ros_helpers import OutsideNode
    from test_trust import _run

    bag = tmp_path / "run"
    with OutsideNode("ward", "--node", "ward_spoofer", "--name", "bed2", "--x", 50.0, "--y", 50.0, "--hz", 20,
                     "--seconds", 150):
        status, summary, err = _run(repo_root, three_beds, bag, ros_domain, "--timeout", "100")
    assert status == 0, "".join(err[-30:])
    assert "all: converged 3/3, collisions: overlap no" in summary, summary
    m = compute_metrics(trajectory_from_bag(bag), load_params())
    assert m.min_clearance > 0.0 and not m.virtual_collision
    assert re.search(r"foreign messages ignored by the agents: \d+ \(bed1 [1-9]\d*, bed2 [1-9]\d*, bed3 [1-9]\d*\)",
                     summary), summary
    assert "/ward_spoofer" in summary, summary  # the simulator's foreign publishers
    logs = bag.parent / "run.logs"
    named = [line for f in logs.glob("bed*.log") for line in f.read_text().splitlines()
             if "ignoring the ward state on /ward/state from /ward_spoofer" in line]
    assert len({line.split("]")[2] for line in named}) == 3, named  # every agent named it
    stats = json.loads((logs / "stats.json").read_text())
    assert "/ward_spoofer" in stats["foreign_publishers"]["/ward/state"]


@pytest.mark.long
def test_agents_of_one_process_share_one_inbox_and_each_reads_every_ward_state(ros, three_beds):
    """A container's agents (here three AgentNodes in one context, realtime) hold one inbox node: the ward
    state reaches the process once, not once per agent (docs/scale.md), and each agent still reads every
    ward state itself, from its state source, and decides alone; the ward converges."""
    from ros_helpers import start_run

    sim, agents = start_run(ros, three_beds, mode="realtime")
    assert ros.spin_until(lambda: sim.started_s is not None, 60.0), sim.not_ready()
    shared = {id(a._inbox._shared) for a in agents.values()}
    probe = ros.node("probe")
    inboxes = [n for n, _ in probe.get_node_names_and_namespaces() if n == "agent_inbox"]
    assert len(shared) == 1 and inboxes == ["agent_inbox"]
    assert ros.spin_until(lambda: sim.done is not None, 60.0)
    assert sim.done == "converged"
    counts = [a.stats["ward_states"] for a in agents.values()]
    assert min(counts) >= 0.9 * sim.published["ward_state"] > 0, (counts, sim.published)
    assert all(a.stats["foreign"] == {} for a in agents.values())
    for a in list(agents.values()):  # the last agent gone takes the inbox node with it
        a._inbox.destroy()
        a._inbox = None
    assert ros.spin_until(lambda: "agent_inbox" not in [n for n, _ in probe.get_node_names_and_namespaces()], 5.0)


def test_a_containers_agents_parse_one_ward_state_and_one_description_once():
    """shared_ward_state and shared_description (what every agent of a container calls on the same bytes)
    give one parse for the same bytes, with the snapshot's arrays read-only (shared), a fresh one for other
    bytes, and every error again, with its field, for every caller."""
    from furniture_dsm.law import Rectangle
    from furniture_dsm.ros import convert as rc
    from furniture_dsm.ros.peers import shared_description
    from furniture_dsm.ros.ward_state import shared_ward_state

    data = serialize_message(ward_state_msg(5, 1, ["a", "b"], [5, 5], np.ones((2, 3)), np.zeros((2, 3))))
    first = shared_ward_state(data, INPUTS)
    assert shared_ward_state(bytes(bytearray(data)), INPUTS) is first  # equal bytes, another object: one parse
    assert first.names == ward_state_from_cdr(data, INPUTS).names == ("a", "b")
    np.testing.assert_array_equal(first.pose, np.ones((2, 3)))
    for column in (first.pose, first.twist, first.stamps_ns):
        with pytest.raises(ValueError):
            column[0] = 0
    other = serialize_message(ward_state_msg(10, 2, ["a", "b"], [10, 10], np.zeros((2, 3)), np.zeros((2, 3))))
    assert shared_ward_state(other, INPUTS) is not first
    bad = serialize_message(ward_state_msg(5, 1, ["a", "a"], [5, 5], np.ones((2, 3)), np.zeros((2, 3))))
    for _ in range(2):
        with pytest.raises(ConfigError, match="names"):
            shared_ward_state(bad, INPUTS)
    topic = "/ward/descriptions"
    desc = serialize_message(rc.description_msg("bed1", Rectangle(2.0, 1.0, 0.9), 2.0, "safe-hdsm"))
    name, parsed = shared_description(desc, topic, INPUTS)
    assert name == "bed1" and parsed.priority == 2.0 and shared_description(desc, topic, INPUTS)[1] is parsed
    bad_desc = serialize_message(rc.description_msg("bed1", Rectangle(2.0, 1.0, 0.9), -1.0, "safe-hdsm"))
    for _ in range(2):
        with pytest.raises(ConfigError) as err:
            shared_description(bad_desc, topic, INPUTS)
        assert err.value.source == "/ward/descriptions[bed1]" and err.value.field == "priority"


def test_a_containers_agents_take_the_descriptions_once_per_period(ros, monkeypatch):
    """The agents of a container read the descriptions at every answer, within milliseconds of each other:
    the inbox takes them from the middleware at most every DESCRIPTIONS_TAKE_PERIOD_S (an empty take costs
    15-40 us), and every agent still reads every description, at the latest one period later."""
    import furniture_dsm.ros.peers as peers
    from furniture_dsm.law import Rectangle
    from furniture_dsm.ros import convert as rc
    from furniture_dsm.ros.qos import ward_descriptions_qos
    from furniture_msgs.msg import AgentDescription

    clock = [1000.0]
    monkeypatch.setattr(peers, "_monotonic", lambda: clock[0])
    node = ros.node("probe")
    a, b = peers.PeerInbox("/bed1", node.context), peers.PeerInbox("/bed2", node.context)
    sub = a._shared.subs["descriptions"]
    takes, taken = [], sub.take_all
    monkeypatch.setattr(sub, "take_all", lambda: takes.append(1) or taken())
    read = {"a": [], "b": []}
    pub = node.create_publisher(AgentDescription, "/ward/descriptions", ward_descriptions_qos())
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    pub.publish(rc.description_msg("bed9", Rectangle(2.0, 1.0, 0.9), 1.0))

    def drain_both():
        a.drain_descriptions(lambda data, gid: read["a"].append(data))
        b.drain_descriptions(lambda data, gid: read["b"].append(data))

    periods = 0
    deadline = time.monotonic() + 10.0
    while not read["a"] and time.monotonic() < deadline:
        clock[0] += 2 * peers.DESCRIPTIONS_TAKE_PERIOD_S  # one take per period, for both agents
        periods += 1
        drain_both()
        time.sleep(0.01)
    assert len(read["a"]) == 1 and read["b"] == read["a"]  # the second agent read it from the inbox's log
    assert len(takes) == periods  # not one take per agent
    pub.publish(rc.description_msg("bed9", Rectangle(2.0, 1.0, 0.9), 5.0))
    time.sleep(0.2)
    drain_both()  # within the period: nothing taken, the new description waits
    assert len(read["a"]) == 1 and len(takes) == periods
    clock[0] += 2 * peers.DESCRIPTIONS_TAKE_PERIOD_S
    drain_both()
    assert len(read["a"]) == len(read["b"]) == 2 and len(takes) == periods + 1
    a.destroy()
    b.destroy()
