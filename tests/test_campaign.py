"""The evaluation campaign (furniture_sim.evaluation, furniture-eval): rows, resume, workers, CLI errors, report."""

import csv
import json

import numpy as np
import pytest
from io_faults import full_disk, listing

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import LAW_DESCRIPTIONS as DSM_LAWS
from furniture_dsm.law import Params
from furniture_sim.evaluation import cli as evaluation_cli
from furniture_sim.evaluation import (ALIASES, COLUMNS, REGISTRY, Campaign, CampaignSettings, GeneratedScenes, Job,
                                      ProcessExecutor, make_jobs, parse_agents, read_rows, resolve_laws,
                                      row_key, run_job, trajectory_path)
from furniture_sim.evaluation.fig9 import aggregate, by_family
from furniture_sim.evaluation.store import KEY_COLUMNS, format_value
from furniture_sim.generator import PaperGeneratorConfig

pytest.importorskip("pyrvo")

# A small campaign: 2 scenarios x N = 3 of both families, short runs (seconds in all).
ALGS = ("hdsm", "safe-hdsm", "orca")
MAX_STEPS = 60
SETTINGS = CampaignSettings(seed=0, params=Params(), max_steps=MAX_STEPS,
                            scenes=(GeneratedScenes(PaperGeneratorConfig()), CampaignSettings().scenes[0]))
JOBS, _ = make_jobs(SETTINGS, ALGS, (3,), 2)


def _results(rows):
    """Rows as sortable tuples of their values as results.csv writes them (NaN, which equals nothing, as '')."""
    return sorted((tuple(format_value(v) for v in r.values()) for r in rows), key=str)


def _run(tmp_path, name, jobs=JOBS, workers=1, **kw):
    c = Campaign(tmp_path / name, SETTINGS)
    c.prepare(overwrite=False)
    c.run(jobs, ProcessExecutor(workers), progress=False, **kw)
    return c


@pytest.fixture(scope="module")
def reference_campaign(tmp_path_factory):
    """The small campaign run once in-process."""
    return _run(tmp_path_factory.mktemp("ref"), "ref")


@pytest.fixture(scope="module")
def reference(reference_campaign):
    """The small campaign's typed rows."""
    return read_rows(reference_campaign.results_path)


def test_a_row_per_job_with_every_column(reference):
    assert len(JOBS) == 2 * 2 * len(ALGS)
    assert {row_key(r) for r in reference} == {tuple(j) for j in JOBS}
    assert {r["scenes"] for r in reference} == {"paper", "ours"}
    for r in reference:
        assert set(r) == set(COLUMNS)
        assert r["steps"] <= MAX_STEPS and r["scene_file"] == ""
        if r["converged"]:
            assert r["converged_position"]


def test_wall_times_go_to_their_own_file(tmp_path):
    c = _run(tmp_path, "t", jobs=JOBS[:3])
    timings = c.store.timings()
    assert set(timings) == {tuple(j) for j in JOBS[:3]} and all(t > 0 for t in timings.values())
    assert c.store.timings_path.read_text().splitlines()[0] == ",".join((*KEY_COLUMNS, "wall_time_s"))


def test_families_draw_different_scenes_with_the_same_keys(reference):
    a = {(r["law"], r["scenario"]): r["min_clearance_m"] for r in reference if r["scenes"] == "paper"}
    b = {(r["law"], r["scenario"]): r["min_clearance_m"] for r in reference if r["scenes"] == "ours"}
    assert set(a) == set(b) and a != b
    assert set(by_family(reference)) == {"paper", "ours"} and list(by_family(reference))[0] == "paper"


def test_worker_count_does_not_change_results(tmp_path, reference_campaign):
    c = _run(tmp_path, "two", workers=2)
    assert c.results_path.read_bytes() == reference_campaign.results_path.read_bytes()


def test_resume_runs_only_what_is_missing_and_loses_nothing(tmp_path, reference):
    c = _run(tmp_path, "part", jobs=JOBS[:2])
    with c.results_path.open("a") as fh:  # an interruption in the middle of a line
        fh.write("paper,safe-hdsm,3,1,0,1,0")
    outcome = c.run(JOBS, ProcessExecutor(2), progress=False)
    assert outcome == {"ran": len(JOBS) - 2, "skipped": 2, "wall_s": outcome["wall_s"]}
    assert _results(read_rows(c.results_path)) == _results(reference)
    again = c.run(JOBS, ProcessExecutor(1), progress=False)
    assert again["ran"] == 0
    meta = json.loads(c.meta_path.read_text())
    assert len(meta["sessions"]) == 2 and meta["sessions"][-1]["complete"]


def test_results_file_is_sorted_and_complete_lines(tmp_path):
    c = _run(tmp_path, "sorted", workers=2)
    text = c.results_path.read_text()
    assert text.endswith("\n")
    rows = list(csv.DictReader(text.splitlines()))
    order = list(REGISTRY)
    keys = [(r["scenes"], order.index(r["law"]), int(r["n_agents"]), int(r["scenario"])) for r in rows]
    assert keys == sorted(keys)


def test_resume_refuses_another_campaign(tmp_path):
    c = _run(tmp_path, "fp", jobs=JOBS[:1])
    other = Campaign(c.out, CampaignSettings(seed=0, params=Params(), max_steps=MAX_STEPS + 1))
    with pytest.raises(ConfigError, match="max_steps"):
        other.check(resume=True, overwrite=False)
    with pytest.raises(ConfigError, match="--resume"):
        Campaign(c.out, SETTINGS).check(resume=False, overwrite=False)
    Campaign(c.out, SETTINGS).check(resume=True, overwrite=False)  # the same campaign: fine


def test_saved_trajectory_is_the_measured_run(tmp_path):
    from furniture_sim.metrics import compute_metrics
    from furniture_sim.simulator import Trajectory

    job = Job("paper", "safe-hdsm", 3, 0, 0)
    c = _run(tmp_path, "traj", jobs=[job], save_trajectories=True)
    row = read_rows(c.results_path)[0]
    traj = Trajectory.load(c.trajectory_dir / "paper-safe-hdsm-3-0.npz")
    assert trajectory_path(c.trajectory_dir, job).exists()
    m = compute_metrics(traj, SETTINGS.params)
    assert row["converged"] == m.converged and row["min_gamma"] == pytest.approx(m.min_gamma, rel=1e-5)
    assert len(traj.t) == row["steps"] + 1
    again_row, _, again = run_job(job, SETTINGS)
    np.testing.assert_array_equal(again.pose, traj.pose)


def test_aggregate_rates_follow_the_protocol():
    base = dict(scenes="paper", n_agents=3, seed=0, steps=10, stopped_by="x", min_clearance_m=1.0, min_gamma=2.0)
    rows = [
        dict(base, law="hdsm", scenario=0, converged=True, converged_position=True, virtual_collision=False,
             overlap=False, relative_distance=1.2),
        dict(base, law="hdsm", scenario=1, converged=True, converged_position=True, virtual_collision=True,
             overlap=False, relative_distance=3.0),
        dict(base, law="orca", scenario=0, converged=True, converged_position=True, virtual_collision=True,
             overlap=False, relative_distance=1.1),
        dict(base, law="orca", scenario=1, converged=False, converged_position=True, virtual_collision=True,
             overlap=True, relative_distance=1.5),
    ]
    cells = aggregate(rows)
    h, o = cells[("hdsm", 3)], cells[("orca", 3)]
    # a virtual collision disqualifies a DSM run; it is left out of D-bar
    assert (h.convergence, h.virtual_collisions, list(h.dbar)) == (50.0, 50.0, [1.2])
    # orca is disqualified by overlaps only
    assert (o.convergence, o.virtual_collisions, o.overlaps, list(o.dbar)) == (50.0, 100.0, 50.0, [1.1])
    assert o.position_convergence == 50.0


@pytest.mark.parametrize("spec, expected", [
    ("3-10", tuple(range(3, 11))), ("3,6,10", (3, 6, 10)), ("5", (5,)), ("3-4,8,4", (3, 4, 8)),
])
def test_parse_agents(spec, expected):
    assert parse_agents(spec) == expected


@pytest.mark.parametrize("spec", ["10-3", "0-5", "abc", "3-", "", "3,,4", "2-99"])
def test_parse_agents_rejects(spec):
    with pytest.raises(ConfigError, match="--agents"):
        parse_agents(spec)


def test_law_registry_and_aliases():
    assert set(DSM_LAWS) <= set(REGISTRY) and "orca" in REGISTRY
    assert all(a.description and a.failure in COLUMNS for a in REGISTRY.values())
    assert resolve_laws("all") == tuple(REGISTRY)
    assert resolve_laws("orca,dsm,hdsm") == ("orca", *DSM_LAWS)
    assert all(set(v) <= set(REGISTRY) for v in ALIASES.values())
    with pytest.raises(ConfigError, match="unknown law 'nope'"):
        resolve_laws("hdsm,nope")


# --- the command line --------------------------------------------------------------------------

def _cli(capsys, *argv):
    code = evaluation_cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, message", [
    (["--laws", "hdsm,magic"], "unknown law"),
    (["--agents", "10-3"], "--agents"),
    (["--agents", "x"], "--agents"),
    (["--scenarios", "0"], "--scenarios"),
    (["--workers", "none"], "--workers"),
    (["--max-steps", "-1"], "--max-steps"),
    (["--scenes", "nowhere"], "--scenes"),
    (["--scenes", "ours,ours"], "--scenes"),
    (["--executor", "threads"], "--executor"),
    (["--bogus"], "unrecognized arguments"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "new"
    code, _, err = _cli(capsys, "--out", str(out), *argv)
    assert code == 2
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists()


def test_unwritable_out_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = _cli(capsys, "--out", str(blocker / "sub"), "--scenarios", "1")
    assert code == 2 and err.startswith("error: --out") and err.count("\n") == 1
    code, _, err = _cli(capsys, "--out", str(blocker), "--scenarios", "1")
    assert code == 2 and "not a directory" in err


def test_list_laws(capsys):
    code, out, _ = _cli(capsys, "--list-laws")
    assert code == 0
    lines = out.splitlines()
    for name, alg in REGISTRY.items():
        assert any(line.split()[0] == name and alg.description in line for line in lines)


def test_cli_campaign_report_and_resume(tmp_path, capsys):
    out = tmp_path / "camp"
    argv = ["--agents", "3", "--scenarios", "1", "--laws", "hdsm,orca", "--max-steps", "30",
            "--workers", "2", "--out", str(out), "--save-trajectories", "--no-progress"]
    code, stdout, err = _cli(capsys, *argv)
    assert code == 0, err
    assert {p.name for p in out.iterdir()} >= {"results.csv", "timings.csv", "campaign.json", "fig9.png",
                                               "summary.md", "trajectories"}
    assert sorted(p.name for p in (out / "trajectories").iterdir()) == ["paper-hdsm-3-0.npz", "paper-orca-3-0.npz"]
    summary = (out / "summary.md").read_text()
    for needle in ("furniture-eval --agents 3", "Wall time", "Machine", "furniture_sim 0.", "(67)"):
        assert needle in summary
    assert len(read_rows(out / "results.csv")) == 2
    code, _, err = _cli(capsys, *argv)  # again without --resume: refused, nothing touched
    assert code == 2 and "--resume" in err
    code, stdout, _ = _cli(capsys, *argv, "--resume")
    assert code == 0 and stdout.startswith("0 simulations run, 2 already done")
    code, _, err = _cli(capsys, *argv, "--resume", "--overwrite")
    assert code == 2
    (out / "fig9.png").unlink()
    code, stdout, _ = _cli(capsys, "--out", str(out), "--report-only")
    assert code == 0 and (out / "fig9.png").exists()
    assert "furniture-eval --agents 3" in (out / "summary.md").read_text()  # the command that ran them
    code, _, err = _cli(capsys, "--out", str(tmp_path / "empty"), "--report-only")
    assert code == 2 and "no results" in err


def test_results_written_before_the_scenes_column_read_as_ours(tmp_path):
    """The committed campaign of the numpy law (no 'scenes', wall times in results.csv) stays readable."""
    legacy = tmp_path / "results.csv"
    legacy.write_text("law,n_agents,scenario,seed,converged,virtual_collision,overlap,relative_distance,steps,"
                      "wall_time_s,converged_position,stopped_by,min_clearance_m,min_gamma\n"
                      "hdsm,3,0,0,1,0,0,1.01987,233,0.0482412,1,converged,1.53936,2.17447\n")
    (row,) = read_rows(legacy)
    assert (row["scenes"], row["scene_file"], row["converged"], row["steps"]) == ("ours", "", True, 233)
    legacy.write_text("a,b\n1,2\n")
    with pytest.raises(ConfigError, match="column missing"):
        read_rows(legacy)


def test_default_campaign_is_the_compared_laws_on_the_paper_family():
    """The paper's three, the recommended law and both ORCAs; the ablation soft-hdsm only when asked."""
    from furniture_sim.evaluation.cli import _parser

    args = _parser().parse_args([])
    assert resolve_laws(args.laws) == tuple(a for a in REGISTRY if a != "soft-hdsm")
    assert args.scenes == "paper" and "soft-hdsm" in resolve_laws("all")
    assert resolve_laws("ablation") == ("hdsm", "soft-hdsm", "drag-hdsm")
    settings = CampaignSettings(scenes=evaluation_cli.parse_scenes(args.scenes))
    jobs, _ = make_jobs(settings, resolve_laws(args.laws), parse_agents(args.agents), int(args.scenarios))
    assert len(jobs) == 6 * 8 * 100 and {j.scenes for j in jobs} == {"paper"}


# --- output and input files of the command line: one line, exit 2, nothing left behind ------------------------

LEGACY_RESULTS = ("law,n_agents,scenario,seed,converged,virtual_collision,overlap,relative_distance,steps,"
                  "wall_time_s,converged_position,stopped_by,min_clearance_m,min_gamma\n"
                  "hdsm,3,0,0,1,0,0,1.01987,233,0.0482412,1,converged,1.53936,2.17447\n")
SMALL = ["--agents", "3", "--scenarios", "1", "--laws", "hdsm", "--max-steps", "5", "--workers", "1",
         "--no-progress"]






@pytest.fixture
def no_campaign(monkeypatch):
    """Make any simulation fail the test: bad files must be refused before the run."""
    def run(*args, **kwargs):
        raise AssertionError("the campaign ran although an output is bad")

    monkeypatch.setattr(Campaign, "run", run)


@pytest.mark.parametrize("name, content, problem", [
    ("results.csv", b"\xff\xd8\xff\xe0 binary\n\x00\x01", "results.csv: not UTF-8 text (byte 0xff at offset 0): not a "
                                                           "furniture-eval results file"),
    ("results.csv", LEGACY_RESULTS.encode() + b"x" * 200_000 + b"\n",
     "results.csv: unreadable CSV (field larger than field limit"),
    ("timings.csv", b"\x89PNG\r\n\x1a\n", "timings.csv: not UTF-8 text (byte 0x89 at offset 0)"),
    ("campaign.json", b"\xff\n", "campaign.json: unreadable campaign record"),
])
def test_report_only_on_an_unreadable_file_is_one_line_and_writes_nothing(tmp_path, capsys, name, content, problem):
    out = tmp_path / "camp"
    out.mkdir()
    (out / "results.csv").write_text(LEGACY_RESULTS)
    (out / name).write_bytes(content)
    before = listing(out)
    code, _, err = _cli(capsys, "--out", str(out), "--report-only")
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"error: {out / problem.split(':')[0]}: ") and problem in err, err
    assert listing(out) == before


def test_a_results_file_cut_inside_a_character_keeps_its_complete_rows(tmp_path):
    f = tmp_path / "results.csv"
    f.write_bytes(LEGACY_RESULTS.encode() + "hdsm,3,1,0,1,0,0,1.0,2,0.1,1,conv€".encode()[:-2])
    assert [r["scenario"] for r in read_rows(f)] == [0]


@pytest.mark.parametrize("blocked, argv", [
    ("fig9.png", SMALL),
    ("summary.md", SMALL),
    ("results.csv", SMALL),
    ("campaign.json", [*SMALL, "--resume"]),
    ("fig9.png", ["--report-only"]),
    ("summary.md", ["--report-only"]),
    ("fig6.png", ["--experiments"]),
    ("experiments.md", ["--experiments"]),
])
def test_outputs_inside_out_are_checked_before_any_work(tmp_path, capsys, monkeypatch, no_campaign, blocked, argv):
    """A file the command would write at its end is a directory: refused at once, nothing written."""
    import furniture_sim.experiments as experiments

    monkeypatch.setattr(experiments, "run_experiments", lambda *a: pytest.fail("the experiments ran"))
    out = tmp_path / "camp"
    (out / blocked).mkdir(parents=True)
    if "--report-only" in argv:
        (out / "results.csv").write_text(LEGACY_RESULTS)
    before = listing(out)
    code, stdout, err = _cli(capsys, "--out", str(out), *argv)
    assert code == 2 and stdout == ""
    assert err.splitlines() == [f"error: --out: {out / blocked}: is a directory"]
    assert listing(out) == before


def test_a_trajectories_file_in_the_way_is_refused_before_the_run(tmp_path, capsys, no_campaign):
    out = tmp_path / "camp"
    out.mkdir()
    (out / "trajectories").write_text("")
    code, _, err = _cli(capsys, "--out", str(out), *SMALL, "--save-trajectories")
    assert code == 2 and err.splitlines() == [f"error: --out: {out / 'trajectories'}: not a directory"]
    assert listing(out) == ["trajectories"]


def test_a_full_disk_during_the_campaign_is_one_line_and_leaves_no_temporary_file(tmp_path, capsys, monkeypatch):
    import errno

    from furniture_sim.evaluation.store import Appender

    def add(self, row, wall_time_s):
        raise OSError(errno.ENOSPC, "No space left on device", str(self.store.results_path))

    monkeypatch.setattr(Appender, "add", add)
    out = tmp_path / "camp"
    code, _, err = _cli(capsys, "--out", str(out), *SMALL)
    assert code == 2
    assert err.splitlines() == [f"error: {out / 'results.csv'}: No space left on device (rows so far kept in "
                                f"{out / 'results.csv'})"]
    assert listing(out) == ["campaign.json", "results.csv", "timings.csv"]


def test_a_report_failing_at_the_end_is_one_line_and_keeps_the_rows(tmp_path, capsys, monkeypatch):
    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", lambda self, path, **kw: full_disk(path))
    out = tmp_path / "camp"
    code, _, err = _cli(capsys, "--out", str(out), *SMALL)
    assert code == 2
    assert err.splitlines() == [f"error: --out: {out / 'fig9.png'}: cannot write (No space left on device) (every "
                                f"row is in {out / 'results.csv'}; redraw with --report-only)"]
    assert listing(out) == ["campaign.json", "results.csv", "timings.csv"]
    assert len(read_rows(out / "results.csv")) == 1


def test_the_progress_bar_counts_runs_and_its_eta_weighs_them_by_n():
    """Issue 25: ``71/120 73%`` (weighted by N, unsaid) read as a wrong count; the percentage now counts
    runs, and the ETA alone weighs the runs by their N."""
    import io

    from furniture_sim.evaluation.runner import Progress

    out = io.StringIO()
    bar = Progress(total_weight=3 + 10, count=2, stream=out)
    bar.update(3.0)  # the small scene first: half the runs, 3/13 of the work
    first = out.getvalue().splitlines()[-1]
    assert "1/2 runs  50%" in first and first.startswith("[" + "#" * 15 + " " * 15 + "]"), first
    bar.update(10.0)
    assert "2/2 runs 100%" in out.getvalue().splitlines()[-1]


def test_fig9_keeps_coinciding_curves_visible_and_fits_the_d_bar_axis(repo_root):
    """Issue 25: four curves at 100 % hid each other and the D-bar axis ran to 2.75 for data under 1.35.
    Now each law has its own marker and a sideways shift, and the D-bar axis fits its boxes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from furniture_sim.evaluation.fig9 import _panels
    from furniture_sim.evaluation.store import read_rows

    rows = [r for r in read_rows(repo_root / "docs/campaign/results.csv")
            if r["scenes"] == "ours" and r["n_agents"] in (3, 4)]
    fig, axes = plt.subplots(3, 1)
    try:
        low, high = _panels(axes, rows, with_paper=False)
        lines = {ln.get_label(): ln for ln in axes[2].get_lines() if not ln.get_label().startswith("_")}
        zero = [ln for ln in lines.values() if not any(ln.get_ydata())]  # e.g. safe-, yield-hdsm, orca-margin
        assert len(zero) >= 2
        assert len({tuple(ln.get_xdata()) for ln in zero}) == len(zero)  # side by side, not on top
        assert len({ln.get_marker() for ln in lines.values()}) == len(lines)
        dbar = np.concatenate([[r["relative_distance"] for r in rows if np.isfinite(r["relative_distance"])]])
        assert np.percentile(dbar, 50) > low and high < 1.5 * np.percentile(dbar, 99)
    finally:
        plt.close(fig)
