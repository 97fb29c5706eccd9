"""furniture-simulate end to end: the trajectory format, the summary, the plot and bad input."""

import os
import subprocess
import sys

import numpy as np
import pytest
from io_faults import full_disk, listing
import yaml

from furniture_dsm.law import Params
from furniture_sim.cli import main
from furniture_dsm.scenario import scenario_from_dict
from furniture_sim.simulator import Trajectory, simulate

THREE = {
    "dt": 0.05,
    "max_steps": 600,
    "agents": [
        dict(name="a", shape="rectangle", length=2, width=1, margin=0.9, start=[-4, 0, 0], goal=[4, 0.5, 0]),
        dict(name="b", shape="rectangle", length=2, width=1, margin=0.9, start=[4, -0.5, 0], goal=[-4, 0, 0]),
        dict(name="person", shape="circle", radius=0.3, margin=0.6, start=[0, 4, 0], controlled=False),
    ],
}


@pytest.fixture
def scenario_file(tmp_path):
    f = tmp_path / "three.yaml"
    f.write_text(yaml.safe_dump(THREE))
    return f


def test_runs_and_writes_the_trajectory_format(scenario_file, tmp_path, capsys):
    out, png = tmp_path / "t.npz", tmp_path / "t.png"
    assert main([str(scenario_file), "--out", str(out), "--plot", str(png)]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("three.yaml [safe-hdsm]: steps=") and "converged=yes" in line and "min_clearance=" in line
    # the person is no agent: not counted as converged (issue 25), said instead
    assert "converged=yes (2/2 agents; 1 uncontrolled bodies)" in line and "\n" not in line
    traj = Trajectory.load(out)
    t, n = len(traj.t), 3
    assert traj.pose.shape == (t, n, 3) and traj.twist.shape == (t, n, 3)
    assert traj.goal.shape == (n, 3) and traj.shapes.shape == (n,)
    assert list(traj.names) == ["a", "b", "person"]
    assert list(traj.kind) == ["rectangle", "rectangle", "circle"]
    assert traj.footprints[2].radius == pytest.approx(0.3) and len(traj.footprints[2].control_points) == 1
    assert traj.bodies().control_points.shape == (n, 2, 2) and np.isnan(traj.bodies().control_points[2, 1]).all()
    assert list(traj.controlled) == [True, True, False]
    assert np.allclose(np.diff(traj.t), 0.05)
    # the uncontrolled person never moves
    assert np.allclose(traj.pose[:, 2], traj.pose[0, 2]) and not traj.twist[:, 2].any()
    # the pose integrates the twist (explicit Euler)
    assert np.allclose(traj.pose[1:, :, :2], traj.pose[:-1, :, :2] + 0.05 * traj.twist[:-1, :, :2])
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["agents"][1].update(length=-1), "three.yaml: agents[1].length: must be > 0"),
    (lambda d: d["agents"][2].update(shape="blob"), "three.yaml: agents[2].shape: unknown shape 'blob'"),
    (lambda d: d["agents"][0].update(start=[4, -0.4, 0]), "three.yaml: agents[1].start: footprint overlaps agents[0]"),
    (lambda d: d.update(law="magic"), "three.yaml: law: unknown law 'magic'"),
    (lambda d: d["agents"][0].update(margin=float("nan")), "three.yaml: agents[0].margin: must be finite"),
    (lambda d: d.update(dt=1000000), "three.yaml: dt: must be <= 1, got 1000000"),
    (lambda d: d.update(dt=1.5), "three.yaml: dt: must be <= 1, got 1.5"),
    (lambda d: d["agents"][1].update(goal=[4, 0.2, 0]),
     "three.yaml: agents[1].goal: footprint of b at its goal overlaps agents[0] (a) at its goal"),
    (lambda d: d["agents"][0].update(goal=[0, 3.5, 0]),
     "three.yaml: agents[0].goal: footprint of a at its goal overlaps agents[2] (person) (uncontrolled, it stays "
     "at its start)"),
    (lambda d: d.update(walls=[dict(points=[[-9, 1.3], [9, 1.3]], thickness=0.2, margin=0.9)]),
     "three.yaml: agents[0].start: footprint of a at its start is 0.7 m from walls[0], less than its margin 0.9 m"),
])
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, edit, message):
    data = yaml.safe_load(yaml.safe_dump(THREE))
    edit(data)
    f = tmp_path / "three.yaml"
    f.write_text(yaml.safe_dump(data))
    out = tmp_path / "t.npz"
    r = subprocess.run([sys.executable, "-m", "furniture_sim.cli", f.name, "--out", out.name], capture_output=True,
                       text=True, cwd=tmp_path)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.stderr.startswith(f"error: {message}")
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not out.exists() and list(tmp_path.iterdir()) == [f]




@pytest.fixture
def no_run(monkeypatch):
    """Make any simulation fail the test: the outputs must be refused before the run."""
    import furniture_sim.cli

    def run(*args, **kwargs):
        raise AssertionError("the run started although an output path is bad")

    monkeypatch.setattr(furniture_sim.cli, "simulate", run)


@pytest.mark.parametrize("argv, message", [
    (["--out", "d.npz"], "error: --out: d.npz: is a directory"),
    (["--out", "file/x.npz"], "error: --out: file/x.npz: file is not a directory"),
    (["--out", "file/a/x.npz"], "error: --out: file/a/x.npz: file is not a directory"),
    (["--out", "t.npz", "--plot", "nowhere/t.png"], "error: --plot: nowhere/t.png: directory nowhere does not exist"),
    (["--out", "t.npz", "--plot", "t.jpg"], "error: --plot: t.jpg: must end in .png"),
    (["--out", "t.npz", "--plot", "p.png"], "error: --plot: p.png: is a directory"),
    (["--out", "fifo.npz"], "error: --out: fifo.npz: exists and is not a regular file"),
])
def test_bad_output_paths_exit_2_before_the_run_and_write_nothing(scenario_file, tmp_path, monkeypatch, capsys,
                                                                  no_run, argv, message):
    """Every output is checked before the run: a bad --plot leaves no --out file (nor a hidden temporary)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.npz").mkdir()
    (tmp_path / "p.png").mkdir()
    (tmp_path / "file").write_text("")
    os.mkfifo(tmp_path / "fifo.npz")
    before = listing(tmp_path)
    assert main([scenario_file.name, *argv]) == 2
    out, err = capsys.readouterr()
    assert err.splitlines() == [message] and out == ""
    assert listing(tmp_path) == before


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux /proc")
def test_an_unwritable_plot_directory_is_refused_before_the_run(scenario_file, tmp_path, capsys, no_run):
    """/proc: no file can be created there, even by root (for whom os.access says yes)."""
    out = tmp_path / "t.npz"
    assert main([str(scenario_file), "--out", str(out), "--plot", "/proc/x.png"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == ["error: --plot: /proc/x.png: cannot create a file in /proc (No such file or directory)"]
    assert listing(tmp_path) == ["three.yaml"]


def test_an_output_directory_as_a_process_exits_2_with_one_line(scenario_file, tmp_path):
    """The entry point itself: one line, no traceback, nothing written (it used to fail after the run with
    IsADirectoryError and leave .d.npz.tmp.npz behind)."""
    (tmp_path / "d.npz").mkdir()
    r = subprocess.run([sys.executable, "-m", "furniture_sim.cli", scenario_file.name, "--out", "d.npz", "--plot",
                        "t.png"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == ["error: --out: d.npz: is a directory"]
    assert listing(tmp_path) == ["d.npz", "three.yaml"] and listing(tmp_path / "d.npz") == []




def test_a_write_failing_after_the_run_is_one_line_and_leaves_no_temporary_file(scenario_file, tmp_path,
                                                                                monkeypatch, capsys):
    import furniture_sim.simulator as simulator

    monkeypatch.setattr(simulator.np, "savez_compressed", full_disk)
    out = tmp_path / "t.npz"
    assert main([str(scenario_file), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [f"error: --out: {out}: cannot write (No space left on device)"]
    assert captured.out == ""
    assert listing(tmp_path) == ["three.yaml"]


def test_a_plot_failing_after_the_run_keeps_the_complete_trajectory_and_no_temporary(scenario_file, tmp_path,
                                                                                     monkeypatch, capsys):
    """The .npz written before is complete (written atomically); only the failed PNG is missing."""
    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", lambda self, path, **kw: full_disk(path))
    out, png = tmp_path / "t.npz", tmp_path / "t.png"
    assert main([str(scenario_file), "--out", str(out), "--plot", str(png)]) == 2
    assert capsys.readouterr().err.splitlines() == [f"error: --plot: {png}: cannot write (No space left on device)"]
    assert listing(tmp_path) == ["t.npz", "three.yaml"]
    assert len(Trajectory.load(out).t) > 1


def test_an_unreadable_scenario_is_one_line(tmp_path, capsys):
    (tmp_path / "dir.yaml").mkdir()
    assert main([str(tmp_path / "dir.yaml")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {tmp_path / 'dir.yaml'}: cannot read file (Is a directory)"]
    (tmp_path / "bin.yaml").write_bytes(b"dt: 0.05\n\xff\xfe")
    assert main([str(tmp_path / "bin.yaml")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {tmp_path / 'bin.yaml'}: not UTF-8 text (byte 0xff at offset 9)"]


def test_bad_law_option(scenario_file, capsys):
    assert main([str(scenario_file), "--law", "nope"]) == 2
    assert capsys.readouterr().err.strip().startswith("error: --law: unknown law 'nope'")


def test_missing_file_and_bad_output_dir(tmp_path, scenario_file, capsys):
    assert main([str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml: cannot read file" in capsys.readouterr().err
    assert main([str(scenario_file), "--out", str(tmp_path / "no" / "t.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_two_phase_step_is_order_independent():
    """Reordering the agents of a scenario reorders the trajectory and nothing else (RVO2-style step)."""
    p = Params()
    sc = scenario_from_dict(THREE)
    rev = dict(THREE, agents=THREE["agents"][::-1])
    a = simulate(sc, p).trajectory
    b = simulate(scenario_from_dict(rev), p).trajectory
    assert np.allclose(a.pose, b.pose[:, ::-1], atol=1e-12)


def test_passive_agent_yields_and_returns():
    """A controlled agent whose goal is its start holds its place, yields when a bed passes, and comes back."""
    data = {"agents": [
        dict(name="bed", shape="rectangle", length=2, width=1, margin=0.9, start=[-5, 0, 0], goal=[5, 0, 0]),
        dict(name="chair", shape="rectangle", length=0.6, width=0.6, margin=0.6, start=[0, 1.2, 0]),
    ]}
    p = Params()
    r = simulate(scenario_from_dict(data), p, "drag-hdsm", max_steps=800)
    chair = r.trajectory.pose[:, 1, :2]
    pushed = np.max(np.hypot(chair[:, 0], chair[:, 1] - 1.2))
    assert pushed > 0.05  # it yielded
    assert np.hypot(chair[-1, 0], chair[-1, 1] - 1.2) < 0.1  # and went back to its place
    assert r.converged


def test_stop_when_still_is_a_true_fixed_point():
    """Two beds stopped by safe-hdsm's emergency stop, far from their goals: every body exactly at rest,
    nothing scripted, so the run ends as a standstill (and running on would change nothing)."""
    data = {"agents": [dict(name="a", shape="rectangle", length=2, width=1, margin=0.9, start=[0, 0, 0],
                            goal=[10, 0, 0]),
                       dict(name="b", shape="rectangle", length=2, width=1, margin=0.9, start=[2.35, 0, np.pi],
                            goal=[-8, 0, np.pi])]}
    sc = scenario_from_dict(data)
    r = simulate(sc, Params(), "safe-hdsm", max_steps=200)
    assert r.stopped_by == "standstill" and not r.converged and r.steps == 0
    longer = simulate(sc, Params(), "safe-hdsm", max_steps=200, stop_when_still=False)
    assert longer.stopped_by == "max_steps"
    assert np.array_equal(longer.trajectory.pose[-1], r.trajectory.pose[-1])  # nothing moved in 200 steps


@pytest.mark.parametrize("law", ["hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm"])
def test_a_scenario_without_controlled_bodies_runs_its_scripts(law):
    """Regression (issue 13): simulate() raised IndexError when no body was controlled (safe and yield)."""
    from furniture_dsm.law import Params
    from furniture_dsm.scenario import scenario_from_dict
    from furniture_sim.simulator import simulate

    sc = scenario_from_dict({"agents": [
        dict(name="p", shape="circle", radius=0.3, margin=0.5, start=[0, 0, 0], controlled=False,
             path=[[0, 0, 0], [1, 0, 2]]),
        dict(name="c", shape="circle", radius=0.3, margin=0.5, start=[3, 0, 0], controlled=False)]})
    r = simulate(sc, Params(), law)
    assert r.converged and r.trajectory.t[-1] == pytest.approx(2.0)
    assert r.trajectory.pose[-1, 0, 0] == pytest.approx(1.0)


def test_yield_hdsm_at_rest_is_not_a_fixed_point_while_urgency_rises():
    """Regression (issue 13): the standstill end assumed a fixed point; under yield-hdsm a blocked agent
    at rest keeps raising its priority, which can set its neighbours moving."""
    import numpy as np

    from furniture_dsm.law import Params
    from furniture_dsm.scenario import scenario_from_dict
    from furniture_sim.simulator import Simulation

    sc = scenario_from_dict({"agents": [dict(name="a", shape="rectangle", length=2, width=1, margin=0.9,
                                             start=[0, 0, 0], goal=[10, 0, 0])]})
    still = np.zeros((1, 3))
    sim = Simulation(sc, Params(), "yield-hdsm")
    assert not sim.at_fixed_point(still)  # its urgency will still rise
    for _ in range(int((Params().urgency.stall_delay_s + Params().urgency.ramp_s) / 0.05) + 2):
        sim.advance(still)
    assert sim.at_fixed_point(still)  # at its highest urgency nothing can change any more
    assert Simulation(sc, Params(), "safe-hdsm").at_fixed_point(still)


@pytest.mark.parametrize("where, agents, note", [
    ("start", [dict(start=[-4, 0, 0], goal=[4, 0.5, 0]), dict(start=[-1.9, 0, 0], goal=[-4, 3, 0])],
     "the scene starts inside a margin"),
    ("goal", [dict(start=[-4, 0, 0], goal=[4, 0, 0]), dict(start=[4, 4, 0], goal=[4, 1.2, 0])],
     "the scene's goals lie inside a margin"),
])
def test_a_scene_starting_or_ending_inside_a_margin_is_said(tmp_path, capsys, where, agents, note):
    """Issue 25: virtual collisions the scene itself puts in (a start or a goal inside another bed's margin)
    are named as the scene's, on a note line after the summary; a clean scene has no note."""
    bed = dict(shape="rectangle", length=2, width=1, margin=0.9)
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump({"dt": 0.05, "max_steps": 400, "agents": [
        dict(name=f"b{k}", **bed, **a) for k, a in enumerate(agents)]}))
    assert main([str(f)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and lines[1].startswith(f"note: {note}"), lines
    assert "wall=" in lines[0]
