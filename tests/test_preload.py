"""furniture_dsm.ros.preload and .spawn: agent processes forked from a preloaded server behave as
processes started the ordinary way (exit status, standard streams, signals, a stand-in that dies
takes its agent with it), and the server starts nothing but the agent executables.

Real processes throughout: the server, the stand-ins and the agent nodes they start."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from furniture_dsm.ros.spawn import PID, PID_FILE_ENV, REFUSED, SOCKET_ENV, request_bytes

AGENT = "furniture_dsm.ros.agent_node"


def _wait(condition, timeout_s=30.0, period_s=0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(period_s)
    return False


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture
def server(ros_domain, tmp_path):
    """A running preload server: ``(process, socket path, its log)``."""
    path = Path(f"/tmp/fdsm-test-{os.getpid()}-{ros_domain}.sock")
    log = tmp_path / "preload.log"
    with log.open("w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "furniture_dsm.ros.preload", str(path), "--idle-exit-s", "120"],
                                stderr=err)
    try:
        assert _wait(path.exists, 60.0), log.read_text()
        assert "ready after" in log.read_text()
        yield proc, path, log
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=20)
        path.unlink(missing_ok=True)


def _spawn(path, args, tmp_path, name="client", **kw):
    env = dict(os.environ, **{SOCKET_ENV: str(path), PID_FILE_ENV: str(tmp_path / f"{name}.pid")})
    out = (tmp_path / f"{name}.log").open("w")
    return subprocess.Popen([sys.executable, "-m", "furniture_dsm.ros.spawn", *args], stdout=out,
                            stderr=subprocess.STDOUT, env=env, **kw)


def _agent_up(path, name, tmp_path, *params):
    """A stand-in started for agent ``name``, once its forked agent is up: ``(stand-in, agent pid)``."""
    client = _spawn(path, [AGENT, "--ros-args", "-p", f"name:={name}", *params], tmp_path)
    pid_file = tmp_path / "client.pid"
    assert _wait(lambda: pid_file.exists() and pid_file.read_text().strip(), 30.0)
    agent = int(pid_file.read_text())
    assert _wait(lambda: f"agent {name}:" in (tmp_path / "client.log").read_text(), 30.0)
    return client, agent


def test_a_bad_parameter_is_the_agent_s_one_line_error_and_exit_status(server, tmp_path):
    _proc, path, _log = server
    client = _spawn(path, [AGENT, "--ros-args", "-p", "name:=1bed"], tmp_path)
    assert client.wait(timeout=30) == 2
    out = (tmp_path / "client.log").read_text()
    assert out.strip().splitlines() == ["error: parameter: name: must match [A-Za-z][A-Za-z0-9_]* (a ROS name), "
                                        "got '1bed'"]  # written by the forked agent to the client's stderr


def test_the_agent_is_the_server_s_child_and_stops_on_the_stand_in_s_sigterm(server, tmp_path):
    proc, path, _log = server
    client = _spawn(path, [AGENT, "--ros-args", "-p", "name:=bed1", "-p", "goal:=[1.0, 0.0, 0.0]"], tmp_path)
    pid_file = tmp_path / "client.pid"
    assert _wait(lambda: pid_file.exists() and pid_file.read_text().strip(), 30.0)
    agent = int(pid_file.read_text())
    assert agent != client.pid
    with open(f"/proc/{agent}/stat") as f:
        fields = f.read().split(") ", 1)[1].split()
    assert int(fields[1]) == proc.pid  # its parent is the server ...
    assert int(fields[2]) == agent  # ... in a process group of its own
    log = tmp_path / "client.log"
    assert _wait(lambda: "agent bed1:" in log.read_text(), 30.0)
    client.send_signal(signal.SIGTERM)
    assert client.wait(timeout=30) == 0  # the agent's own exit status
    assert "SIGTERM: stopping" in log.read_text()
    assert _wait(lambda: not _alive(agent), 10.0)


def test_a_stand_in_killed_outright_takes_its_agent_with_it(server, tmp_path):
    _proc, path, _log = server
    client, agent = _agent_up(path, "bed2", tmp_path)
    client.kill()
    client.wait(timeout=10)
    assert _wait(lambda: not _alive(agent), 15.0), "the agent outlived its stand-in"
    assert "SIGTERM: stopping" in (tmp_path / "client.log").read_text()  # stopped cleanly (zero command first)


def test_the_server_starts_nothing_but_the_agent_executables(server, tmp_path):
    _proc, path, _log = server
    out = subprocess.run([sys.executable, "-m", "furniture_dsm.ros.spawn", "os", "x"], capture_output=True, text=True,
                         env=dict(os.environ, **{SOCKET_ENV: str(path)}), timeout=30)
    assert out.returncode == 2 and out.stderr.startswith("error: spawn: module: must be one of")
    # a hand-made request for another module: refused by the server itself
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(str(path))
    data = request_bytes(AGENT, [])
    body = json.loads(data[4:])
    body["module"] = "subprocess"
    raw = json.dumps(body).encode()
    socket.send_fds(sock, [len(raw).to_bytes(4, "little") + raw], [0, 1, 2])
    reply = sock.recv(1)
    assert reply == REFUSED and reply != PID
    assert b"is not an agent executable" in sock.recv(4096)
    sock.close()


def test_without_a_server_the_stand_in_becomes_the_agent(ros_domain, tmp_path):
    env = dict(os.environ, **{SOCKET_ENV: str(tmp_path / "absent.sock")})
    log = tmp_path / "agent.log"
    with log.open("w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "furniture_dsm.ros.spawn", AGENT, "--ros-args", "-p",
                                 "name:=bed3"], stderr=err, env=env)
    try:
        assert _wait(lambda: "agent bed3:" in log.read_text(), 30.0)
        cmdline = Path(f"/proc/{proc.pid}/cmdline").read_bytes().split(b"\0")
        assert cmdline[1:3] == [b"-m", AGENT.encode()]  # the same pid now runs python -m agent_node
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0


def test_the_server_stops_its_agents_when_stopped(server, tmp_path):
    proc, path, log = server
    client, agent = _agent_up(path, "bed4", tmp_path)
    proc.terminate()
    assert proc.wait(timeout=30) == 0
    assert not _alive(agent) and not path.exists()
    assert client.wait(timeout=10) == 0  # the agent stopped on SIGTERM and its stand-in reports it
    assert "1 agent process(es) started" in log.read_text()
