"""``furniture-eval``: the quantitative comparison of Fig 9 (and, with ``--experiments``, Fig 6 and 7).

Runs every (scenes, law, N, scenario) simulation on all cores (or a Dask cluster) and writes
into ``--out``: ``results.csv`` (a row per simulation, appended as each finishes, sorted at the
end), ``timings.csv`` (the wall time of each), ``campaign.json`` (the settings and code that decide
the results, and a record of each session), ``fig9.png`` and ``summary.md`` (per scene family);
with ``--save-trajectories`` also ``trajectories/*.npz``.

Why ``--scenes paper`` is the default: the command's figure and tables put the paper's curves
beside ours, and that comparison means something only on the paper's scene distribution; on our
sparser generator (``ours``) every law looks better than on the paper's scenes, so a default run
on it would overstate our lead over the paper. ``ours`` stays available as a separate, easier result.

Exit status: 0 done; 1 a simulation failed; 2 bad input (one line ``error: ...`` per problem,
nothing written), or a file that cannot be read or written (a results.csv that is not text, a
full disk: one line, the rows written so far kept); 130 interrupted (the rows written so far are
kept: continue with ``--resume``). The output directory and every file the command will write
into it are checked before any work (:mod:`furniture_sim.outputs`).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
from pathlib import Path
from typing import Optional, Sequence

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import load_params

from ..outputs import atomic_write, check_output_dir, check_output_file, error_line, writing
from .laws import ALIASES, DEFAULT_LAWS, REGISTRY, resolve_laws
from .executors import parse_executor
from .jobs import CampaignSettings, make_jobs, parse_agents
from .runner import Campaign
from .scenes import DEFAULT_SCENES, SceneFileErrors, parse_scenes

__all__ = ["main", "DEFAULT_OUT"]

#: Where results go without ``--out`` (git-ignored).
DEFAULT_OUT = "out/eval"
#: Exit status of an interrupted campaign (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad usage as one line ``error: ...`` with status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="furniture-eval", description="The quantitative comparison of Fig 9 (random scenarios, "
                "every law, all cores or a Dask cluster, resumable); with --experiments, Fig 6 and 7.")
    p.add_argument("--scenes", default=DEFAULT_SCENES,
                   help="comma-separated scene families and directories: paper (the authors' sampling; default: "
                        "the comparison with the paper is made on it), ours (our sparser generator), rooms (beds "
                        "between walls: corridors, doors and wards, kind = scene index mod 3), or a "
                        "directory of scenario files (every *.yaml in it, any N and shapes, each run once; "
                        "named after the directory in results.csv)")
    p.add_argument("--agents", default="3-10", help="numbers of beds: LO-HI, a list (3,6,10) or both (default 3-10; "
                   "paper and ours only: a rooms scene's size follows from its index)")
    p.add_argument("--scenarios", default="100", help="random scenarios per number of beds (default 100; generated "
                   "families only; rooms: scenes in all)")
    p.add_argument("--laws", "--algorithms", dest="laws", default=DEFAULT_LAWS,
                   help=f"comma-separated names or aliases ({', '.join(ALIASES)}); default {DEFAULT_LAWS}")
    p.add_argument("--seed", default="0", help="campaign seed, integer >= 0 (default 0)")
    p.add_argument("--executor", default="process",
                   help="process (a pool of worker processes; default), dask (a Dask LocalCluster on this machine) "
                        "or dask://HOST:PORT (an existing Dask scheduler); results are the same on each")
    p.add_argument("--workers", default="auto", help="worker processes of the pool or the LocalCluster, or auto "
                   "(every core; default)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    p.add_argument("--save-trajectories", action="store_true", help="also write trajectories/*.npz")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --out, skipping finished rows")
    p.add_argument("--overwrite", action="store_true", help="discard the campaign in --out and start again")
    p.add_argument("--max-steps", help="step budget per run (default: the scenario's, 1000)")
    p.add_argument("--params", help="parameter YAML (default: config/params.yaml)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--report-only", action="store_true",
                   help="only redraw fig9.png and summary.md from the results.csv in --out (simulates nothing)")
    p.add_argument("--list-laws", "--list-algorithms", dest="list_laws", action="store_true",
                   help="print each law with a description and exit")
    p.add_argument("--experiments", action="store_true",
                   help="run the qualitative experiments (Fig 6, Fig 7) into --out instead of the campaign")
    return p


def _int(text: str, option: str, minimum: int) -> int:
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise ConfigError(option, "", f"must be an integer, got {text!r}") from None
    if value < minimum:
        raise ConfigError(option, "", f"must be >= {minimum}, got {value}")
    return value


#: The files a campaign writes into ``--out`` (besides ``trajectories/``), and those of ``--report-only``.
CAMPAIGN_FILES = ("results.csv", "timings.csv", "campaign.json", "fig9.png", "summary.md")
REPORT_FILES = ("fig9.png", "summary.md")


def _check_out_files(out: Path, names: Sequence[str]) -> None:
    """Raise :class:`ConfigError` unless each file ``names`` of an existing ``out`` can be written (none is a
    directory or a special file): checked before any work, so a campaign never fails at its end."""
    if out.is_dir():
        for name in names:
            check_output_file(out / name, "--out")


def _make_out_dir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise ConfigError("--out", "", f"{path}: cannot write ({exc.strerror or exc})") from None


def _list_laws() -> str:
    width = max(map(len, [*REGISTRY, *ALIASES]))
    lines = [f"{name:<{width}}  {alg.description}" for name, alg in REGISTRY.items()]
    lines += [f"{name:<{width}}  alias: {','.join(names)}" for name, names in ALIASES.items()]
    return "\n".join(lines)


def _report(campaign: Campaign, command: str) -> None:
    from .fig9 import plot_fig9, summary_markdown

    rows = campaign.store.rows()
    if not rows:
        return
    meta = campaign.load_meta()
    timings = campaign.store.timings()
    with writing("--out", campaign.out / "fig9.png"):
        plot_fig9(rows, campaign.out / "fig9.png")
    text = summary_markdown(rows, command=command, sessions=meta.get("sessions", []),
                            fingerprint=meta.get("fingerprint", {}), timings=timings,
                            descriptions=meta.get("scenes", {}))
    with writing("--out", campaign.out / "summary.md"):
        atomic_write(campaign.out / "summary.md", text)


def _experiments(out: Path, params) -> int:
    """``--experiments``: the paper's figures other than Fig 9 (furniture_sim.experiments)."""
    from ..experiments import OUTPUT_FILES, run_experiments

    _check_out_files(out, OUTPUT_FILES)
    _make_out_dir(out)
    print(run_experiments(params, out))
    return 0


def _report_only(out: Path, params, command: str) -> int:
    """``--report-only``: redraw fig9.png and summary.md from the results already in ``out``."""
    _check_out_files(out, REPORT_FILES)
    campaign = Campaign(out, CampaignSettings(params=params))
    if not campaign.store.rows():
        raise ConfigError("--report-only", "", f"no results in {campaign.results_path}")
    _report(campaign, campaign.last_command() or command)
    print(f"wrote {out / 'fig9.png'}, {out / 'summary.md'}")
    return 0


def _plan(args, out: Path, params):
    """Check every argument of a campaign run and make its jobs: (campaign, jobs, executor, notes).

    Raises ConfigError (or OSError) on the first bad one, before anything is written."""
    _check_out_files(out, CAMPAIGN_FILES)
    if args.save_trajectories and (out / "trajectories").exists():
        check_output_dir(out / "trajectories", "--out")
    agents = parse_agents(args.agents)
    laws = resolve_laws(args.laws)
    scenarios = _int(args.scenarios, "--scenarios", 1)
    seed = _int(args.seed, "--seed", 0)
    workers = None if args.workers == "auto" else _int(args.workers, "--workers", 1)
    executor = parse_executor(args.executor, workers)
    max_steps = None if args.max_steps is None else _int(args.max_steps, "--max-steps", 1)
    if args.resume and args.overwrite:
        raise ConfigError("--resume", "", "cannot be combined with --overwrite")
    scenes = parse_scenes(args.scenes)
    campaign = Campaign(out, CampaignSettings(seed=seed, params=params, scenes=scenes, max_steps=max_steps))
    campaign.check(resume=args.resume, overwrite=args.overwrite)
    jobs, left_out = make_jobs(campaign.settings, laws, agents, scenarios)
    if not jobs:
        raise ConfigError("--laws", "", "no law can run any of these scenes")
    executor.check()
    _make_out_dir(out)
    return campaign, jobs, executor, left_out


def _run(args, campaign: Campaign, jobs, executor, command: str) -> int:
    """Run the jobs and write the report; every failure is one line (the rows so far are kept)."""
    try:
        campaign.prepare(overwrite=args.overwrite)
        outcome = campaign.run(jobs, executor, save_trajectories=args.save_trajectories,
                               progress=not args.no_progress, command=command)
    except KeyboardInterrupt:
        n = len(campaign.store.rows())
        print(f"\ninterrupted: {n} rows kept in {campaign.results_path}; continue with --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ConfigError as exc:  # the executor could not start (an unreachable scheduler): nothing ran
        print(f"error: {error_line(exc)}", file=sys.stderr)
        return 2
    except (OSError, UnicodeDecodeError) as exc:  # writing the results (a full disk): not the simulations' fault
        print(f"error: {error_line(exc)} (rows so far kept in {campaign.results_path})", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - a failed simulation: one line, rows so far kept
        print(f"error: simulation failed: {type(exc).__name__}: {' '.join(str(exc).split())} (rows so far kept "
              f"in {campaign.results_path})", file=sys.stderr)
        return 1
    try:
        _report(campaign, command)
    except (ConfigError, OSError, UnicodeDecodeError) as exc:
        print(f"error: {error_line(exc)} (every row is in {campaign.results_path}; redraw with --report-only)",
              file=sys.stderr)
        return 2
    out = campaign.out
    print(f"{outcome['ran']} simulations run, {outcome['skipped']} already done, {outcome['wall_s']:.1f} s; "
          f"wrote {campaign.results_path}, {out / 'fig9.png'}, {out / 'summary.md'}")
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # usage errors (already printed as one line) and --help
        return int(exc.code or 0)
    command = shlex.join(["furniture-eval", *argv])
    if args.list_laws:
        print(_list_laws())
        return 0
    try:
        out = check_output_dir(args.out, "--out")
        params = load_params(args.params)
        if args.experiments:
            return _experiments(out, params)
        if args.report_only:
            return _report_only(out, params, command)
        campaign, jobs, executor, left_out = _plan(args, out, params)
    except (ConfigError, OSError, UnicodeDecodeError) as exc:  # OSError: whatever else the file system says
        print(f"error: {error_line(exc)}", file=sys.stderr)
        return 2
    except SceneFileErrors as exc:
        for e in exc.errors:
            print(f"error: {e}", file=sys.stderr)
        return 2
    for line in left_out:
        print(f"note: {line}", file=sys.stderr)
    return _run(args, campaign, jobs, executor, command)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
