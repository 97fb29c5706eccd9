"""scripts/load_test.py --table: a run whose footprints overlapped outlives the table's work directory
(its bag, logs and trajectory are what the analysis of a safety failure needs)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "load_test.py"


def _load_test():
    spec = importlib.util.spec_from_file_location("load_test", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run_dir(root: Path) -> Path:
    run = root / "work" / "run3_n200_k20_1"
    (run / "bag").mkdir(parents=True)
    (run / "bag" / "bag_0.mcap").write_bytes(b"mcap")
    (run / "trajectory.npz").write_bytes(b"npz")
    return run


def test_an_overlapping_run_is_moved_out_of_the_work_directory(tmp_path):
    lt = _load_test()
    run = _run_dir(tmp_path)
    keep = tmp_path / "kept"
    keep.mkdir()
    kept = lt.keep_overlapping({"n": 200, "per_process": 20, "overlap": True}, run, keep)
    assert kept is not None and kept.parent.parent == keep and kept.name == run.name
    assert kept.parent.name.startswith("furniture_overlap_n200_k20_")
    assert (kept / "bag" / "bag_0.mcap").read_bytes() == b"mcap" and (kept / "trajectory.npz").is_file()
    assert not run.exists()


def test_a_clean_run_stays_and_keep_leaves_everything_in_place(tmp_path):
    lt = _load_test()
    run = _run_dir(tmp_path)
    assert lt.keep_overlapping({"n": 200, "per_process": 20, "overlap": False}, run, tmp_path) is None
    assert run.is_dir()
    assert lt.keep_overlapping({"n": 200, "per_process": 20, "overlap": True}, run, None) == run  # --keep
    assert run.is_dir()
