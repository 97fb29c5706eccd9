"""scripts/run_scenario.sh end to end: 3 agent processes + the simulator, the bag read back by two readers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from furniture_sim.bag import read_bag
from furniture_sim.replay import trajectory_from_bag
from furniture_sim.simulator import Trajectory
from ros_helpers import processes_mentioning
from test_readme import readme_run_summary, summary_kinds

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_TIMEOUT_S = 120
AGENTS = ("bed1", "bed2", "bed3")
EXPECTED_TOPICS = {"/clock", "/markers", "/tf", "/diagnostics", "/scenario", "/params", "/furniture_sim/run",
                   "/ward/state"} | {
    f"/{a}/{t}" for a in AGENTS for t in ("odom", "cmd_vel", "description", "footprint")}


def _script(repo_root: Path) -> list[str]:
    return ["bash", str(repo_root / "scripts" / "run_scenario.sh")]


@pytest.fixture(scope="module")
def lockstep_run(repo_root, tmp_path_factory):
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    bag = tmp_path_factory.mktemp("run") / "three_beds"
    res = subprocess.run([*_script(repo_root), str(repo_root / "config/scenarios/three_beds.yaml"), "--mode",
                          "lockstep", "--bag", str(bag), "--timeout", "100", "--allow-operator", "/teleop"],
                         capture_output=True, text=True,
                         timeout=RUN_TIMEOUT_S)
    return res, bag


def test_run_converges_and_prints_a_summary(lockstep_run):
    res, bag = lockstep_run
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.splitlines()
    rows = {line.split()[0]: line.split() for line in lines if line.split() and line.split()[0] in AGENTS}
    assert set(rows) == set(AGENTS)
    assert all(r[1] == "yes" for r in rows.values())  # converged
    assert any(line.startswith("all: converged 3/3, collisions: overlap no") for line in lines)
    assert Path(f"{bag}.png").stat().st_size > 10_000
    # the README's sample summary is this summary's shape: the same kinds of line in the same order and
    # the same table header (issue 25: it had drifted from the real one)
    sample = readme_run_summary()
    summary = lines[next(i for i, line in enumerate(lines) if line.startswith("run: ")):]
    assert summary_kinds(summary) == summary_kinds(sample), (summary, sample)
    assert next(line for line in summary if line.startswith("agent ")) == next(
        line for line in sample if line.startswith("agent "))
    assert "ROS_DOMAIN_ID=" in res.stderr


def test_an_allowed_operator_gets_shared_control_of_every_bed(lockstep_run):
    """--allow-operator without --raw-operator: the agents take the operator (shared control), the simulator
    does not (its allow_teleop stays empty: no raw control)."""
    _, bag = lockstep_run
    logs = Path(f"{bag}.logs")
    for name in AGENTS:
        assert f"shared control by /teleop on /{name}/operator/cmd_vel" in (logs / f"{name}.log").read_text()
    assert json.loads((logs / "stats.json").read_text())["allow_teleop"] == []


def test_no_process_is_left_behind(lockstep_run):
    """Neither the processes started with the bag's path nor the preload server and the agents it forked
    (their command line is the server's, which names its socket)."""
    _, bag = lockstep_run
    assert processes_mentioning(str(bag)) == {}
    log = (Path(f"{bag}.logs") / "preload.log").read_text()
    socket_path = log.split("ready after", 1)[1].split(", ", 1)[1].split(")", 1)[0]
    assert socket_path.endswith("preload.sock") and processes_mentioning(socket_path) == {}
    assert f"SIGTERM: stopping; {len(AGENTS)} agent process(es) started" in log  # every agent was forked by it
    assert not Path(socket_path).exists()


def test_bag_reads_back_with_rosbags(lockstep_run):
    _, bag = lockstep_run
    counts = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/tf":
                assert {t.child_frame_id for t in msg.transforms} == {f"{a}/base_link" for a in AGENTS}
                assert {t.header.frame_id for t in msg.transforms} == {"map"}
            elif conn.topic == "/bed1/odom":
                assert (msg.header.frame_id, msg.child_frame_id) == ("map", "bed1/base_link")
    assert set(counts) == EXPECTED_TOPICS
    # lockstep: every state answered once, then the agent's stop when the simulator said the run ended
    assert counts["/bed1/odom"] == counts["/tf"] == counts["/clock"] == counts["/bed1/cmd_vel"] - 1
    assert counts["/furniture_sim/run"] == 2  # running, ended


def test_bag_reads_back_with_mcap(lockstep_run):
    _, bag = lockstep_run
    (mcap_file,) = bag.glob("*.mcap")
    topics = set()
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            topics.add(channel.topic)
            if channel.topic == "/markers":
                assert {m.header.frame_id for m in decoded.markers} == {"map"}
    assert topics == EXPECTED_TOPICS


def test_bag_trajectory_matches_the_simulator_record(lockstep_run):
    _, bag = lockstep_run
    recorded = Trajectory.load(Path(f"{bag}.logs") / "trajectory.npz")
    replayed = trajectory_from_bag(bag)
    assert np.max(np.abs(replayed.pose - recorded.pose)) <= 1e-12
    assert np.max(np.abs(replayed.twist - recorded.twist)) <= 1e-12


def test_bad_scenario_exits_2_with_one_line(repo_root, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents:\n  - name: b1\n    shape: hexagon\n    margin: 0.5\n    start: [0, 0, 0]\n")
    res = subprocess.run([*_script(repo_root), str(bad), "--bag", str(tmp_path / "bag")], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"error: {bad}: agents[0].shape: unknown shape 'hexagon' (expected one of rectangle, circle)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]  # nothing left behind


def test_unknown_scenario_name_exits_2_with_one_line(repo_root, tmp_path):
    res = subprocess.run([*_script(repo_root), "no_such_room", "--bag", str(tmp_path / "bag")], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("error: SCENARIO: 'no_such_room': no such file, and no scenario of that name (known: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, message", [
    (["--mode", "fast"], "error: --mode: must be realtime or lockstep, got 'fast'"),
    (["--timeout", "soon"], "error: --timeout: must be a number of seconds >= 0, got 'soon'"),
    (["--frobnicate"], "error: --frobnicate: unknown option (see --help)"),
    (["--domain-id", "300"], "error: --domain-id: must be an integer in 0..232, got '300'"),
    (["--allow-operator", "teleop"],
     "error: --allow-operator: must be a fully qualified node name such as /teleop, got 'teleop'"),
    (["--raw-operator"], "error: --raw-operator: needs --allow-operator NODE"),
])
def test_bad_option_exits_2_with_one_line(repo_root, args, message):
    res = subprocess.run([*_script(repo_root), *args], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [message]


#: A bag this large has recorded steps of the run (the three beds record about 60 kB per second of run).
RUNNING_BAG_BYTES = 100_000


def _mcap_bytes(bag) -> int:
    return sum(f.stat().st_size for f in bag.glob("*.mcap")) if bag.is_dir() else 0


def _default_sigint() -> None:
    """In the child before exec: SIGINT to its default, as in a terminal. A test run started in the
    background of a non-interactive shell inherits SIGINT ignored, and bash cannot trap a signal that was
    ignored when it started: the script then ran on to convergence (exit 0) in such a fresh-clone CI run."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.long
def test_sigint_stops_every_process_and_leaves_a_complete_bag(repo_root, tmp_path):
    bag = tmp_path / "interrupted"
    proc = subprocess.Popen([*_script(repo_root), str(repo_root / "config/scenarios/three_beds.yaml"),
                             "--bag", str(bag)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    started = threading.Event()
    err: list[str] = []

    def read() -> None:
        for line in proc.stderr:
            err.append(line)
            if "run starts" in line:
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        # the run has started once the log says so or the bag grows (it is flushed every 0.5 s); once in
        # many runs the log line came too late and the three beds converged (11.6 s) before the SIGINT
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not started.is_set() and _mcap_bytes(bag) < RUNNING_BAG_BYTES:
            time.sleep(0.05)
        assert time.monotonic() < deadline, "".join(err[-20:])
        time.sleep(1.0)  # a second of realtime run: some steps recorded
        assert proc.poll() is None, "".join(err[-20:])  # still running: the SIGINT is what ends it
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    assert proc.returncode == 130, "".join(err[-20:])
    assert processes_mentioning(str(bag)) == {}
    it = read_bag(bag)
    n = sum(1 for _ in it)
    assert it.report.finalized and n > 0
    assert "all: converged" in out  # the summary of what was recorded
