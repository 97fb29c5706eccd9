"""Output files of the command-line tools (furniture_sim.outputs): checked before any work, written
atomically, no temporary file left behind on any path."""

import errno
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from io_faults import full_disk, listing

from furniture_dsm.errors import ConfigError
from furniture_sim.outputs import (atomic_output, atomic_write, check_output_dir, check_output_file, error_line,
                                   writing)




@pytest.fixture
def blocker(tmp_path):
    """A regular file standing where a directory would be needed."""
    f = tmp_path / "file"
    f.write_text("x")
    return f


def test_a_new_or_existing_regular_file_is_accepted_and_nothing_is_written(tmp_path):
    (tmp_path / "old.npz").write_bytes(b"old")
    before = listing(tmp_path)
    assert check_output_file(None, "--out", ".npz") is None
    assert check_output_file(str(tmp_path / "new.npz"), "--out", ".npz") == tmp_path / "new.npz"
    assert check_output_file(tmp_path / "old.npz", "--out", ".npz") == tmp_path / "old.npz"
    assert check_output_file(tmp_path / "any.name", "--out") == tmp_path / "any.name"  # no suffix required
    assert listing(tmp_path) == before  # the writability probe leaves nothing
    assert (tmp_path / "old.npz").read_bytes() == b"old"


@pytest.mark.parametrize("make, suffix, problem", [
    (lambda d, f: "x.jpg", ".png", "x.jpg: must end in .png"),
    (lambda d, f: str(d / "x.NPZ"), ".npz", "x.NPZ: must end in .npz"),
    (lambda d, f: str(d / "dir.npz"), ".npz", "dir.npz: is a directory"),
    (lambda d, f: str(d / "missing" / "x.npz"), ".npz", "missing/x.npz: directory {d}/missing does not exist"),
    (lambda d, f: str(f / "x.npz"), ".npz", "file/x.npz: {d}/file is not a directory"),
    (lambda d, f: str(f / "a" / "b" / "x.npz"), ".npz", "file/a/b/x.npz: {d}/file is not a directory"),
    (lambda d, f: str(d / "fifo.npz"), ".npz", "fifo.npz: exists and is not a regular file"),
    (lambda d, f: "", None, "'': not a file name"),
    (lambda d, f: str(d / ".."), None, "/..: not a file name"),
    (lambda d, f: str(d / ("n" * 300 + ".npz")), ".npz", "(File name too long)"),
])
def test_a_bad_output_path_is_one_line_naming_the_option_and_the_path(tmp_path, blocker, make, suffix, problem):
    (tmp_path / "dir.npz").mkdir()
    os.mkfifo(tmp_path / "fifo.npz")
    before = listing(tmp_path)
    path = make(tmp_path, blocker)
    with pytest.raises(ConfigError) as e:
        check_output_file(path, "--out", suffix)
    msg = str(e.value)
    assert msg.startswith(f"--out: {path[:150]}" if path else "--out: ''"), msg
    assert problem.format(d=tmp_path) in msg and "\n" not in msg, msg
    assert listing(tmp_path) == before


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_a_directory_no_file_can_be_created_in_is_refused_even_for_root():
    """os.access says yes to root everywhere: the check creates a file for real."""
    with pytest.raises(ConfigError, match=r"^--plot: /proc/x\.png: cannot create a file in /proc \("):
        check_output_file("/proc/x.png", "--plot", ".png")
    with pytest.raises(ConfigError, match=r"^--out: /proc/campaign: not writable"):
        check_output_dir("/proc/campaign", "--out")


def test_output_directory(tmp_path, blocker):
    assert check_output_dir(tmp_path, "--out") == tmp_path
    assert check_output_dir(tmp_path / "new" / "deeper", "--out") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # nothing created
    for path, problem in ((blocker, "not a directory"), (blocker / "sub", f"{blocker} is not a directory")):
        with pytest.raises(ConfigError) as e:
            check_output_dir(path, "--out")
        assert str(e.value) == f"--out: {path}: {problem}"
    assert listing(tmp_path) == ["file"]


def test_atomic_output_replaces_the_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "t.npz"
    target.write_bytes(b"old")
    with atomic_output(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".t.npz.") and tmp.name.endswith(".tmp.npz")
        assert tmp.exists() and target.read_bytes() == b"old"  # the old file until the block ends
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new"
    assert listing(tmp_path) == ["t.npz"]


@pytest.mark.parametrize("failure", [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()])
def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path, failure):
    target = tmp_path / "t.png"
    target.write_bytes(b"old")
    with pytest.raises(type(failure)):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"half")
            raise failure
    assert target.read_bytes() == b"old"
    assert listing(tmp_path) == ["t.png"]


def test_a_failed_rename_removes_the_temporary(tmp_path):
    target = tmp_path / "t.npz"
    with pytest.raises(IsADirectoryError):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"new")
            target.mkdir()  # the path became a directory while the file was written
            (target / "inside").write_text("")
    assert listing(tmp_path) == ["t.npz", "t.npz/inside"]


def test_temporary_files_are_private_to_each_writer_and_get_the_usual_permissions(tmp_path):
    target = tmp_path / "t.csv"
    with atomic_output(target) as a, atomic_output(target) as b:
        assert a != b  # two writers of one output never write into each other's file
    umask = os.umask(0)
    os.umask(umask)
    atomic_write(target, "é\n")
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert target.read_bytes() == "é\n".encode("utf-8")
    assert listing(tmp_path) == ["t.csv"]


def test_a_planted_link_at_the_temporary_name_is_never_written_through(tmp_path, monkeypatch):
    import furniture_sim.outputs as outputs

    victim = tmp_path / "victim"
    victim.write_text("keep")
    tokens = iter(["aaaaaaaa", "bbbbbbbb"])
    monkeypatch.setattr(outputs.secrets, "token_hex", lambda n: next(tokens))
    (tmp_path / ".t.txt.aaaaaaaa.tmp.txt").symlink_to(victim)
    atomic_write(tmp_path / "t.txt", "new")
    assert victim.read_text() == "keep" and (tmp_path / "t.txt").read_text() == "new"
    assert listing(tmp_path) == [".t.txt.aaaaaaaa.tmp.txt", "t.txt", "victim"]


def test_writers_of_the_tools_leave_nothing_when_the_write_fails(tmp_path, monkeypatch):
    """Trajectory.save, save_atomically (PNG), atomic_write (CSV, Markdown): a full disk halfway."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from furniture_dsm.law import Params
    from furniture_sim import simulator
    from furniture_sim.plotting import save_atomically
    from furniture_dsm.scenario import scenario_from_dict


    sc = scenario_from_dict({"max_steps": 2, "agents": [dict(name="a", shape="circle", radius=0.3, margin=0.3,
                                                             start=[0, 0, 0], goal=[1, 0, 0])]})
    traj = simulator.simulate(sc, Params()).trajectory
    monkeypatch.setattr(simulator.np, "savez_compressed", full_disk)
    with pytest.raises(OSError):
        traj.save(tmp_path / "t.npz")
    fig = plt.figure()
    monkeypatch.setattr(fig, "savefig", full_disk)
    with pytest.raises(OSError):
        save_atomically(fig, tmp_path / "t.png")
    plt.close(fig)
    monkeypatch.setattr(Path, "write_text", lambda self, *a, **k: full_disk(self))
    with pytest.raises(OSError):
        atomic_write(tmp_path / "summary.md", "text")
    assert listing(tmp_path) == []


def test_writing_and_error_line_make_one_line():
    with pytest.raises(ConfigError) as e:
        with writing("--out", "out/t.npz"):
            raise OSError(errno.ENOSPC, "No space left on device", "out/.t.npz.1234.tmp.npz")
    assert str(e.value) == "--out: out/t.npz: cannot write (No space left on device)"
    assert error_line(e.value) == str(e.value)
    assert error_line(PermissionError(errno.EACCES, "Permission denied", "/x/y")) == "/x/y: Permission denied"
    assert (error_line(OSError(errno.EXDEV, "Invalid cross-device link", "a", None, "b"))
            == "a: b: Invalid cross-device link")
    with pytest.raises(UnicodeDecodeError) as u:
        b"ok\xff".decode("utf-8")
    assert error_line(u.value) == "not utf-8 text (byte 0xff at offset 2)"
    assert error_line(ConfigError("f.yaml", "dt", "must be\nfinite")) == "f.yaml: dt: must be finite"
    assert len(error_line(OSError("x" * 5000))) <= 400


def test_the_simulator_trajectory_still_round_trips(tmp_path):
    from furniture_dsm.law import Params
    from furniture_dsm.scenario import scenario_from_dict
    from furniture_sim.simulator import Trajectory, simulate

    sc = scenario_from_dict({"max_steps": 3, "agents": [dict(name="a", shape="circle", radius=0.3, margin=0.3,
                                                             start=[0, 0, 0], goal=[1, 0, 0])]})
    traj = simulate(sc, Params()).trajectory
    path = traj.save(tmp_path / "t.npz")
    again = Trajectory.load(path)
    assert all(np.array_equal(getattr(traj, k), getattr(again, k)) for k in Trajectory.FIELDS)
    assert listing(tmp_path) == ["t.npz"]


def test_a_name_without_suffix_is_written_exactly_there(tmp_path):
    """numpy appends .npz, and matplotlib .png, to a name without one: the writers never let them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from furniture_dsm.law import Params
    from furniture_sim.plotting import save_atomically
    from furniture_dsm.scenario import scenario_from_dict
    from furniture_sim.simulator import Trajectory, simulate

    sc = scenario_from_dict({"max_steps": 2, "agents": [dict(name="a", shape="circle", radius=0.3, margin=0.3,
                                                             start=[0, 0, 0], goal=[1, 0, 0])]})
    traj = simulate(sc, Params()).trajectory
    traj.save(tmp_path / "trajectory")
    assert len(Trajectory.load(tmp_path / "trajectory").t) == len(traj.t)
    fig = plt.figure()
    try:
        save_atomically(fig, tmp_path / "picture")
    finally:
        plt.close(fig)
    assert (tmp_path / "picture").read_bytes()[:4] == b"\x89PNG"
    assert listing(tmp_path) == ["picture", "trajectory"]
