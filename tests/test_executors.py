"""Where the campaign runs (furniture_sim.evaluation.executors): the process pool and Dask give the same
results.csv, byte for byte, and a Dask campaign resumes like any other. Real Dask clusters of 2 worker
processes on the loopback interface."""

import json

import pytest

from furniture_dsm.errors import ConfigError
from furniture_sim.evaluation import (Campaign, CampaignSettings, DaskExecutor, ProcessExecutor, cli, make_jobs,
                                      parse_executor, parse_scenes)

pytest.importorskip("pyrvo")
distributed = pytest.importorskip("distributed")

# Both families, every law, N = 3 and 4, 2 scenes each, 80 steps: 48 short runs.
ARGS = ["--scenes", "paper,ours", "--agents", "3,4", "--scenarios", "2", "--max-steps", "80", "--no-progress"]


def _cli(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


@pytest.fixture(scope="module")
def pool_results(tmp_path_factory):
    """results.csv of the small campaign on the process pool (2 workers)."""
    out = tmp_path_factory.mktemp("pool") / "camp"
    assert cli.main([*ARGS, "--workers", "2", "--out", str(out)]) == 0
    return (out / "results.csv").read_bytes()


@pytest.mark.long
def test_local_cluster_gives_the_pools_results_byte_for_byte(tmp_path, capsys, pool_results):
    out = tmp_path / "dask"
    stdout = _cli(capsys, *ARGS, "--executor", "dask", "--workers", "2", "--out", str(out))
    assert stdout.startswith("48 simulations run")
    assert (out / "results.csv").read_bytes() == pool_results
    session = json.loads((out / "campaign.json").read_text())["sessions"][-1]
    assert session["executor"] == "dask LocalCluster, 2 workers" and session["complete"]


@pytest.mark.long
def test_a_scheduler_address_resumes_a_campaign_begun_on_the_pool(tmp_path, capsys, pool_results, monkeypatch):
    """Half the jobs on the pool, the rest on a running cluster (dask://HOST:PORT): the same file. Workers
    that run other code than this process are refused first."""
    import furniture_sim.evaluation.provenance as provenance

    out = tmp_path / "resumed"
    settings = CampaignSettings(seed=0, max_steps=80, scenes=parse_scenes("paper,ours"))
    jobs, _ = make_jobs(settings, ("hdsm", "drag-hdsm", "safe-hdsm", "yield-hdsm", "orca", "orca-margin"), (3, 4), 2)
    campaign = Campaign(out, settings)
    campaign.prepare(overwrite=False)
    campaign.run(jobs[: len(jobs) // 2], ProcessExecutor(1), progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address.removeprefix("tcp://")
        with monkeypatch.context() as patch:
            patch.setattr(provenance, "code_hash", lambda: "0" * 16)  # this process only: the workers differ
            code = cli.main([*ARGS, "--executor", f"dask://{address}", "--out", str(tmp_path / "other")])
            err = capsys.readouterr().err
        assert code == 2 and "runs other code" in err and err.count("\n") == 1
        assert not (tmp_path / "other").exists()
        stdout = _cli(capsys, *ARGS, "--executor", f"dask://{address}", "--out", str(out), "--resume")
        assert len(cluster.workers) == 2
    assert stdout.startswith(f"{len(jobs) - len(jobs) // 2} simulations run, {len(jobs) // 2} already done")
    assert (out / "results.csv").read_bytes() == pool_results


@pytest.mark.parametrize("spec, kind", [("process", ProcessExecutor), ("dask", DaskExecutor),
                                        ("dask://127.0.0.1:8786", DaskExecutor)])
def test_parse_executor(spec, kind):
    executor = parse_executor(spec, 3)
    assert isinstance(executor, kind)
    if spec.startswith("dask://"):
        assert executor.address == "tcp://127.0.0.1:8786" and "scheduler tcp://127.0.0.1:8786" in executor.describe()
    else:
        assert "3 workers" in executor.describe()


@pytest.mark.parametrize("spec", ["threads", "dask://", "dask://host", "dask://host:port", "dask://:8786",
                                  "dask://h:70000"])
def test_bad_executor_is_one_line(spec, tmp_path, capsys):
    with pytest.raises(ConfigError, match="--executor"):
        parse_executor(spec, 2)
    code = cli.main(["--executor", spec, "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: --executor") and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_unreachable_scheduler_is_one_line_and_runs_nothing(tmp_path, capsys, monkeypatch):
    import furniture_sim.evaluation.executors as executors

    monkeypatch.setattr(executors, "DASK_TIMEOUT_S", 2)
    out = tmp_path / "x"
    code = cli.main([*ARGS, "--executor", "dask://127.0.0.1:9", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err and err.count("\n") == 1
    assert not (out / "results.csv").exists()
