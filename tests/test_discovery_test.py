"""scripts/discovery_test.py: complete discovery of 3 participant processes, simple and server mode, and a
loud failure when the discovery server is not there."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "discovery_test.py"
BIN = Path(sys.executable).parent
#: Generous for 3 processes on a loaded 2-core machine; complete discovery takes about 2 s here.
RUN_TIMEOUT_S = 25

pytestmark = pytest.mark.skipif(
    not ((BIN / "fastdds").exists() and (BIN / "fast-discovery-server").exists()),
    reason=f"Fast DDS discovery server tool (fastdds, fast-discovery-server) not installed in {BIN}")


def run_script(tmp_path: Path, *args: str) -> tuple[subprocess.CompletedProcess, list[dict]]:
    out = tmp_path / "results.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--sizes", "3", "--idle", "1", "--json", str(out), *args],
                          capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    return done, json.loads(out.read_text())


def assert_no_process_left(result: dict) -> None:
    assert "stop_problems" not in result, result["stop_problems"]
    for pid in result["pids"]:
        assert not Path(f"/proc/{pid}").exists() or "discovery_test.py" not in \
            Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace"), f"pid {pid} left running"


@pytest.mark.long
def test_three_participants_discover_each_other_in_both_modes(tmp_path):
    done, results = run_script(tmp_path, "--mode", "simple,server", "--timeout", str(RUN_TIMEOUT_S))
    assert done.returncode == 0, done.stderr
    assert [(r["n"], r["mode"]) for r in results] == [(3, "simple"), (3, "server")]
    for r in results:
        assert r["complete"], r.get("error")
        assert 0 < r["discovery_s"] < RUN_TIMEOUT_S
        assert r["discovery_from_last_node_s"] <= r["discovery_s"]
        assert r["discovery_packets"] > 0 and r["discovery_bytes"] > 0
        assert r["discovery_cpu_s"] >= 0 and r["startup_cpu_s"] > 0
        assert len(r["pids"]) == 3 + (r["mode"] == "server")
        assert_no_process_left(r)
    assert results[1]["server"].startswith("127.0.0.1:") and results[1]["super_client"] is True
    assert "| 3 | server |" in done.stdout and "FAILED" not in done.stdout


@pytest.mark.long
def test_missing_server_fails_loudly_without_a_time(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a port where no server listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    done, results = run_script(tmp_path, "--mode", "server", "--timeout", "6",
                               "--server-address", f"127.0.0.1:{port}")
    assert done.returncode == 1
    (r,) = results
    assert not r["complete"]
    assert "discovery incomplete after 6 s" in r["error"] and "0/3 discovered all" in r["error"]
    assert "discovery_s" not in r and "discovery_bytes" not in r
    assert "FAILED: discovery incomplete" in done.stdout
    assert_no_process_left(r)
    assert Path(r["logs"], "logs", "0.log").exists()  # a failed run keeps the participants' logs
    shutil.rmtree(r["logs"])


def test_bad_arguments_give_one_line(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), "--mode", "simple,gossip"], capture_output=True, text=True)
    assert done.returncode != 0
    assert done.stderr.strip().splitlines() == ["error: --mode: expected values from simple, server, multicast, "
                                                "got 'simple,gossip'"]
