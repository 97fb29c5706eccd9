"""Start an agent process from the preloaded server (:mod:`furniture_dsm.ros.preload`), or normally.

    python -m furniture_dsm.ros.spawn furniture_dsm.ros.agent_node --ros-args -p name:=bed1 ...

With ``$FURNITURE_PRELOAD_SOCKET`` naming a running server, the server forks the agent process
(its Python, numpy, rclpy and the compiled law already loaded: about 0.15 s of CPU instead of
1.5 s, which is what 30 agents starting together on 2 cores wait for, docs/scale.md "Start-up").
This process stays as its stand-in: the agent writes to this process's stdin, stdout and stderr,
a signal sent here (SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2) is passed on to it, and
this process ends as the agent ended (its exit status, or the signal that killed it). If this
process is killed outright, the server stops the agent. ``$FURNITURE_AGENT_PID_FILE``, if set,
receives the agent's own pid (for CPU sampling).

Without a server (the variable unset, the socket absent, or a server of another Python), this
process *becomes* the agent (``exec``): the same command, started the ordinary way. Only the
standard library is imported here, so that the stand-in costs nothing.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import sys

__all__ = ["ALLOWED_MODULES", "SOCKET_ENV", "PID_FILE_ENV", "main"]

#: The environment variable naming the server's socket (a path).
SOCKET_ENV = "FURNITURE_PRELOAD_SOCKET"
#: The environment variable naming a file that receives the agent's pid.
PID_FILE_ENV = "FURNITURE_AGENT_PID_FILE"
#: What the server starts: the agent executables, nothing else.
ALLOWED_MODULES = ("furniture_dsm.ros.agent_node", "furniture_dsm.ros.agent_container")
FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1, signal.SIGUSR2)
#: Replies of the server: the agent's pid, its wait status, or a refusal (then a normal start).
PID, EXITED, REFUSED = b"P", b"X", b"E"
_LEN = struct.Struct("<I")
_INT = struct.Struct("<i")


def _exec(module: str, args: list) -> None:
    os.execv(sys.executable, [sys.executable, "-m", module, *args])


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionError("the preload server closed the connection")
        data += chunk
    return data


def _connect(path: str):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.connect(path)
    except OSError:
        sock.close()
        return None
    return sock


def request_bytes(module: str, args: list) -> bytes:
    """The request for ``python -m module args`` as this process would run it."""
    body = json.dumps({"module": module, "argv": [module, *args], "env": dict(os.environ), "cwd": os.getcwd(),
                       "python": os.path.realpath(sys.executable)}).encode()
    return _LEN.pack(len(body)) + body


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-h"], ["--help"]):
        print(f"usage: agent_spawn MODULE [ARGS ...]   (MODULE: {' | '.join(ALLOWED_MODULES)})\n\n{__doc__.strip()}")
        return 0
    if not argv or argv[0] not in ALLOWED_MODULES:
        print(f"error: spawn: module: must be one of {', '.join(ALLOWED_MODULES)}, got "
              f"{argv[0] if argv else 'nothing'!r}", file=sys.stderr)
        return 2
    module, args = argv[0], argv[1:]
    path = os.environ.get(SOCKET_ENV, "")
    sock = _connect(path) if path else None
    if sock is None:
        _exec(module, args)  # no server: the ordinary start, this process becomes the agent
    pending: list = []
    child = {"pid": None}

    def forward(signum, _frame):
        if child["pid"] is None:
            pending.append(signum)
        else:
            try:
                os.kill(child["pid"], signum)
            except ProcessLookupError:
                pass

    for sig in FORWARDED:
        signal.signal(sig, forward)
    try:
        socket.send_fds(sock, [request_bytes(module, args)], [0, 1, 2])
        kind = _recv_exact(sock, 1)
        if kind == REFUSED:
            (n,) = _LEN.unpack(_recv_exact(sock, _LEN.size))
            why = _recv_exact(sock, n).decode(errors="replace")
            print(f"spawn: the preload server refused ({why}): starting {module} the ordinary way", file=sys.stderr)
            sock.close()
            for sig in FORWARDED:
                signal.signal(sig, signal.SIG_DFL)
            _exec(module, args)
        (pid,) = _INT.unpack(_recv_exact(sock, _INT.size))
        child["pid"] = pid
        pid_file = os.environ.get(PID_FILE_ENV)
        if pid_file:
            with open(pid_file, "w") as f:
                f.write(f"{pid}\n")
        for sig in pending:
            forward(sig, None)
        while True:
            try:
                kind = _recv_exact(sock, 1)
                break
            except InterruptedError:  # pragma: no cover - PEP 475 retries; kept for clarity
                continue
        (status,) = _INT.unpack(_recv_exact(sock, _INT.size))
    except ConnectionError:
        print("spawn: the preload server went away: the agent is stopped with it", file=sys.stderr)
        return 1
    if status < 0:  # killed by a signal: die of the same one, as the agent did
        for sig in FORWARDED:
            signal.signal(sig, signal.SIG_DFL)
        os.kill(os.getpid(), -status)
        return 128 - status
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
