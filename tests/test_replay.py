"""furniture-replay: a bag back to a trajectory, a PNG, a GIF, and republished on its topics."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from io_faults import full_disk, listing
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from furniture_msgs.msg import AgentDescription
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.qos import COMMAND_QOS, LATCHED_QOS, STATE_QOS, TF_QOS
from furniture_dsm.law import Circle, Rectangle
from furniture_sim.bag import BagWriter
from furniture_sim.replay import main, trajectory_from_bag
from furniture_sim.simulator import Trajectory

from ros_helpers import RosHarness, start_run

NS = 1_000_000_000


@pytest.fixture(scope="module")
def recorded(repo_root, tmp_path_factory):
    """A lockstep run of three_beds over ROS: (bag, the simulator's own trajectory)."""
    import os

    from conftest import lock_domain, release_domain

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    d = tmp_path_factory.mktemp("replay")
    bag, npz = d / "bag", d / "sim.npz"
    domain_id, lock = lock_domain()
    try:
        with RosHarness(domain_id) as ros:
            sim, _ = start_run(ros, repo_root / "config/scenarios/three_beds.yaml", bag=bag, trajectory_file=npz)
            assert ros.spin_until(lambda: sim.done is not None, 90.0), sim.not_ready()
            sim.close()
    finally:
        release_domain(lock)
    return bag, Trajectory.load(npz)


@pytest.mark.long
@pytest.mark.ros
def test_npz_png_and_gif(recorded, tmp_path, capsys):
    bag, sim_traj = recorded
    out = {k: tmp_path / f"run.{k}" for k in ("npz", "png", "gif")}
    assert main([str(bag), "--npz", str(out["npz"]), "--png", str(out["png"]), "--gif", str(out["gif"])]) == 0
    traj = Trajectory.load(out["npz"])
    for field in Trajectory.FIELDS:
        a, b = getattr(traj, field), getattr(sim_traj, field)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=field)
        else:
            assert (a == b).all(), field
    assert out["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    gif = out["gif"].read_bytes()
    assert gif[:6] == b"GIF89a" and gif.count(b"\x21\xf9\x04") > 50  # an animation: many frames
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically


@pytest.mark.long
@pytest.mark.ros
def test_republish_at_recorded_timing(recorded, ros_domain):
    bag, sim_traj = recorded
    got = {"odom": [], "scenario": [], "tf": [], "description": []}
    arrival = []
    cmd_vel_qos = []
    with RosHarness(ros_domain) as ros:
        probe = ros.node("probe")
        probe.create_subscription(Odometry, "/bed1/odom", lambda m: (got["odom"].append(rc.odometry_state(m)),
                                                                     arrival.append(time.monotonic())), STATE_QOS)
        probe.create_subscription(String, "/scenario", lambda m: got["scenario"].append(m.data), LATCHED_QOS)
        probe.create_subscription(TFMessage, "/tf", got["tf"].append, TF_QOS)
        probe.create_subscription(AgentDescription, "/bed2/description", got["description"].append, LATCHED_QOS)
        proc = subprocess.Popen([sys.executable, "-m", "furniture_sim.replay", str(bag), "--republish", "--rate",
                                 "5", "--delay", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

        def replaying() -> bool:
            infos = probe.get_publishers_info_by_topic("/bed1/cmd_vel")
            if infos and not cmd_vel_qos:
                cmd_vel_qos.append(infos[0].qos_profile)
            return proc.poll() is not None

        try:
            assert ros.spin_until(replaying, 60.0)
            ros.spin_until(lambda: False, 0.3)  # drain what is still in flight
        finally:
            if proc.poll() is None:
                proc.kill()
        out, err = proc.communicate()
    assert proc.returncode == 0, err
    assert "not republishing" not in err  # every topic, /tf too
    assert {t.child_frame_id for t in got["tf"][-1].transforms} == {"bed1/base_link", "bed2/base_link",
                                                                     "bed3/base_link"}
    assert rc.description_from_msg(got["description"][-1], "bed2").footprint.kind == "rectangle"
    # republished with the recorded (live) QoS: cmd_vel as the agents publish it (reliable, volatile)
    assert cmd_vel_qos and (cmd_vel_qos[0].reliability, cmd_vel_qos[0].durability) == (COMMAND_QOS.reliability,
                                                                                      COMMAND_QOS.durability)
    assert len(got["scenario"]) == 1 and "bed1" in got["scenario"][0], (len(got["odom"]), err)
    # volatile messages sent before the probe matched are lost to it (as with ros2 bag play)
    stamps = [s for s, _, _ in got["odom"]]
    assert stamps == sorted(stamps) and len(stamps) >= 20
    spacing = np.median(np.diff(arrival))
    assert spacing == pytest.approx(sim_traj.dt / 5, rel=0.5)  # the recorded timing, 5 times faster
    k = int(round(stamps[-1] / NS / sim_traj.dt))
    assert np.allclose(got["odom"][-1][1], sim_traj.pose[k, 0], atol=1e-12)


@pytest.mark.ros
def test_a_bag_republished_over_a_live_run_takes_nothing_over(recorded, ros_domain, repo_root):
    """Item 3 of issue 13: another run's bag republished on the live topics (its odometry, commands and
    descriptions, other clocks and other publishers) during a lockstep run: every agent keeps taking its
    odometry from the live simulator and the simulator its commands from the agents; the replayed ones are
    ignored, counted and named, and the run is the in-process one to 1e-9. Before, the agents answered
    replayed states and the simulator took replayed commands as answers."""
    from furniture_dsm.law import load_params
    from furniture_dsm.scenario import load_scenario
    from furniture_sim.simulator import simulate

    bag, _ = recorded
    path = repo_root / "config/scenarios/three_beds.yaml"
    with RosHarness(ros_domain) as ros:
        sim, agents = start_run(ros, path)
        assert ros.spin_until(lambda: sim.run.step_index >= 5, 60.0), sim.not_ready()
        # hold the run (nothing is spun) until the replay's publishers are up and it publishes
        proc = subprocess.Popen([sys.executable, "-m", "furniture_sim.replay", str(bag), "--republish", "--rate", "1"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 30.0
        while sim.count_publishers("/bed1/odom") < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        try:
            assert ros.spin_until(lambda: all(a.stats["foreign"].get(f"/{n}/odom", 0) > 0 for n, a in agents.items()),
                                  30.0), {n: a.stats["foreign"] for n, a in agents.items()}
            assert ros.spin_until(lambda: sim.done is not None, 60.0)
            ignored = sim.ignored_commands
        finally:
            proc.kill()
            proc.wait()
    assert sim.done == "converged"
    reference = simulate(load_scenario(path), load_params()).trajectory
    traj = sim.run.trajectory()
    assert traj.pose.shape == reference.pose.shape and np.max(np.abs(traj.pose - reference.pose)) <= 1e-9
    assert all(a.stats["restarts"] == 0 and a.stats["errors"] == 0 for a in agents.values())
    assert {who for per in ignored.values() for who in per} == {"/furniture_replay"}, ignored
    assert sum(sum(per.values()) for per in ignored.values()) > 0


def _descriptions_bag(bag):
    """A bag of two bodies without /scenario: descriptions, odometry, a goal, commands (5 steps)."""
    bed = Rectangle(2.0, 1.0, 0.9)
    chair = Circle(0.3, 0.2)
    with BagWriter(bag) as w:
        for name, fp, prio in (("bed", bed, 1.0), ("chair", chair, 2.0)):
            w.add_topic(f"/{name}/description", "furniture_msgs/msg/AgentDescription", latched=True)
            w.add_topic(f"/{name}/odom", "nav_msgs/msg/Odometry")
            w.write(f"/{name}/description", 0, serialize_message(rc.description_msg(name, fp, prio)))
        w.add_topic("/bed/cmd_vel", "geometry_msgs/msg/Twist")
        w.add_topic("/bed/goal", "geometry_msgs/msg/PoseStamped")
        w.write("/bed/goal", 0, serialize_message(rc.pose_stamped_msg([5.0, 1.0, 0.5])))
        for k in range(5):
            stamp = k * NS // 10
            w.write("/bed/odom", stamp, serialize_message(rc.odometry_msg("bed", stamp, [0.1 * k, 0.0, 0.0],
                                                                         [1.0, 0.0, 0.0])))
            w.write("/chair/odom", stamp, serialize_message(rc.odometry_msg("chair", stamp, [0.0, 3.0, 0.0],
                                                                           [0.0, 0.0, 0.0])))
            w.write("/bed/cmd_vel", stamp, serialize_message(rc.twist_msg([1.0, 0.0, 0.0])))
    return bag


def test_bag_without_scenario_is_read_from_descriptions(tmp_path):
    """Agents' descriptions, odometry, commands and goals are enough (e.g. a bag of real robots)."""
    bag = _descriptions_bag(tmp_path / "bag")
    traj = trajectory_from_bag(bag)
    assert list(traj.names) == ["bed", "chair"]
    assert list(traj.kind) == ["rectangle", "circle"]
    assert list(traj.controlled) == [True, False]
    assert traj.priority.tolist() == [1.0, 2.0]
    np.testing.assert_allclose(traj.t, [0.0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(traj.goal[0], [5.0, 1.0, 0.5])
    np.testing.assert_allclose(traj.goal[1], [0.0, 3.0, 0.0])  # uncontrolled: where it was last
    np.testing.assert_allclose(traj.twist[:, 0], np.tile([1.0, 0.0, 0.0], (5, 1)))
    np.testing.assert_allclose(traj.pose[:, 0, 0], [0.0, 0.1, 0.2, 0.3, 0.4])


@pytest.mark.parametrize("argv, message", [
    (["/no/such/bag", "--png", "x.png"], "error: /no/such/bag: no such bag"),
    (["{bag}", "--png", "x.jpg"], "error: --png: x.jpg: must end in .png"),
    (["{bag}", "--npz", "/no/dir/x.npz"], "error: --npz: /no/dir/x.npz: directory /no/dir does not exist"),
    (["{bag}", "--republish", "--rate", "0"], "error: --rate: must be > 0, got 0"),
    (["{bag}", "--republish", "--delay", "-1"], "error: --delay: must be >= 0, got -1"),
    (["{bag}"], "error: furniture-replay: nothing to do: give --png, --gif, --npz or --republish"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, message):
    bag = tmp_path / "empty_bag"
    bag.mkdir()
    assert main([a.format(bag=bag) for a in argv]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [message]


def test_empty_bag_directory_is_an_error(tmp_path, capsys):
    bag = tmp_path / "b"
    bag.mkdir()
    assert main([str(bag), "--npz", str(tmp_path / "x.npz")]) == 2
    assert capsys.readouterr().err.startswith("error: no .mcap file in bag directory")




@pytest.fixture
def outputs_dir(tmp_path, monkeypatch):
    """A working directory holding a small bag and what stands in the way of outputs."""
    import os

    monkeypatch.chdir(tmp_path)
    _descriptions_bag(tmp_path / "bag")
    (tmp_path / "d.npz").mkdir()
    (tmp_path / "file").write_text("")
    os.mkfifo(tmp_path / "fifo.gif")
    return tmp_path


@pytest.mark.parametrize("argv, message", [
    (["--npz", "d.npz"], "error: --npz: d.npz: is a directory"),
    (["--png", "file/x.png"], "error: --png: file/x.png: file is not a directory"),
    (["--npz", "run.npz", "--gif", "nowhere/run.gif"], "error: --gif: nowhere/run.gif: directory nowhere does not "
                                                        "exist"),
    (["--npz", "run.npz", "--png", "run.png", "--gif", "fifo.gif"], "error: --gif: fifo.gif: exists and is not a "
                                                                     "regular file"),
    (["--npz", "run.npz", "--gif", "run.png"], "error: --gif: run.png: must end in .gif"),
])
def test_bad_output_paths_exit_2_before_the_bag_is_read(outputs_dir, monkeypatch, capsys, argv, message):
    """Every output is checked first: a bad --gif leaves no --npz, no --png and no hidden temporary file."""
    import furniture_sim.replay as replay

    def read(*args, **kwargs):
        raise AssertionError("the bag was read although an output path is bad")

    monkeypatch.setattr(replay, "trajectory_and_report", read)
    before = listing(outputs_dir)
    assert main(["bag", *argv]) == 2
    out, err = capsys.readouterr()
    assert err.splitlines() == [message] and out == ""
    assert listing(outputs_dir) == before


def test_outputs_are_written_and_leave_no_temporary_file(outputs_dir, capsys):
    before = listing(outputs_dir)
    assert main(["bag", "--npz", "run.npz", "--png", "run.png", "--gif", "run.gif"]) == 0
    assert listing(outputs_dir) == sorted(before + ["run.gif", "run.npz", "run.png"])
    assert len(Trajectory.load(outputs_dir / "run.npz").t) == 5


@pytest.mark.parametrize("option, target, patch", [
    ("--npz", "run.npz", "numpy"),
    ("--png", "run.png", "savefig"),
    ("--gif", "run.gif", "animation"),
])
def test_a_failed_write_is_one_line_and_leaves_no_temporary_file(outputs_dir, monkeypatch, capsys, option, target,
                                                                 patch):
    import matplotlib.animation
    from matplotlib.figure import Figure

    import furniture_sim.simulator as simulator


    if patch == "numpy":
        monkeypatch.setattr(simulator.np, "savez_compressed", full_disk)
    elif patch == "savefig":
        monkeypatch.setattr(Figure, "savefig", lambda self, path, **kw: full_disk(path))
    else:
        def save(self, path, **kwargs):
            self._draw_was_started = True  # (no "deleted without rendering" warning at exit)
            full_disk(path)

        monkeypatch.setattr(matplotlib.animation.Animation, "save", save)
    before = listing(outputs_dir)
    assert main(["bag", option, target]) == 2
    assert capsys.readouterr().err.splitlines() == [f"error: {option}: {target}: cannot write (No space left on "
                                                    "device)"]
    assert listing(outputs_dir) == before


def test_an_unreadable_bag_is_one_line(tmp_path, capsys):
    (tmp_path / "dir_bag" / "run.mcap").mkdir(parents=True)
    assert main([str(tmp_path / "dir_bag"), "--npz", str(tmp_path / "x.npz")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {tmp_path / 'dir_bag'}: cannot read bag ({tmp_path / 'dir_bag' / 'run.mcap'}: Is a directory)"]
    binary = tmp_path / "binary_bag"
    binary.mkdir()
    (binary / "metadata.yaml").write_bytes(b"\xff\xfe\x00garbage")
    (binary / "run.mcap").write_bytes(b"\x89MCAP0\r\n")
    assert main([str(binary), "--npz", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith(f"error: {binary}: ") and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["binary_bag", "dir_bag"]
