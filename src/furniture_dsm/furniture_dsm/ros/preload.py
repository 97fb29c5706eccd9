"""A preloaded server that forks agent processes: start-up at scale (issue 23, docs/scale.md "Start-up").

    python -m furniture_dsm.ros.preload SOCKET [--idle-exit-s 600]

An agent process started the ordinary way spends about 1.5 s of CPU before its node exists
(measured: Python and numpy 0.2 s, rclpy 0.1 s, numba 0.3 s, the rest of the imports 0.2 s, the
compiled law loaded from its cache 0.5 s); 30 of them on 2 cores take 30-40 s to come up. This
server pays that once: it imports the agent executables, loads every kernel, then listens on a
Unix socket (created only when ready, in a directory of its own) and forks one process per
request of :mod:`furniture_dsm.ros.spawn`. A forked agent is an ordinary agent process of its
own (its own rclpy context, DDS participant and node; nothing is shared at run time): it only
skips the loading. It costs about 0.15 s of CPU.

Safe by construction: the server never starts a thread or an rclpy context (a fork copies only
the calling thread), starts only :data:`~furniture_dsm.ros.spawn.ALLOWED_MODULES`, only for a
client of the same user (``SO_PEERCRED``) running the same Python, and each forked agent runs in
its own process group with the client's environment, working directory and standard streams.
A client that goes away takes its agent with it (SIGTERM, then SIGKILL after
:data:`KILL_AFTER_S`). On SIGTERM or SIGINT the server stops every agent it forked and exits;
with nothing running for ``--idle-exit-s`` it exits by itself. It runs the code it loaded: a
source edit needs a new server (the scripts start one per run).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import selectors
import signal
import socket
import struct
import sys
import time
import traceback

from .spawn import _INT, _LEN, ALLOWED_MODULES, EXITED, PID, REFUSED, _recv_exact

__all__ = ["KILL_AFTER_S", "main", "serve"]

#: s a forked agent has to stop after SIGTERM (its client went away, or the server stops) before SIGKILL.
KILL_AFTER_S = 5.0
#: s the server waits for a connected client's request.
REQUEST_TIMEOUT_S = 5.0
_TICK_S = 0.1


def preload() -> None:
    """Import what the agents run and load every kernel (what each fork then skips)."""
    for module in ALLOWED_MODULES:
        importlib.import_module(module)
    from ..agent.decision import warm_up

    warm_up()


def _peer_uid(conn: socket.socket) -> int:
    creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    return struct.unpack("3i", creds)[1]


def _refuse(conn: socket.socket, why: str) -> None:
    body = why.encode()
    try:
        conn.sendall(REFUSED + _LEN.pack(len(body)) + body)
    except OSError:
        pass
    conn.close()


def _read_request(conn: socket.socket):
    """``(request, fds)`` of a client, or raise ValueError with why it is refused."""
    conn.settimeout(REQUEST_TIMEOUT_S)
    head, fds, _flags, _addr = socket.recv_fds(conn, _LEN.size, 3)
    try:
        if len(fds) != 3:
            raise ValueError(f"expected 3 file descriptors, got {len(fds)}")
        head += _recv_exact(conn, _LEN.size - len(head))
        (n,) = _LEN.unpack(head)
        request = json.loads(_recv_exact(conn, n))
        if _peer_uid(conn) != os.getuid():
            raise ValueError("a client of another user")
        if request.get("module") not in ALLOWED_MODULES:
            raise ValueError(f"module {request.get('module')!r} is not an agent executable")
        if request.get("python") != os.path.realpath(sys.executable):
            raise ValueError(f"another Python ({request.get('python')}; this server runs {sys.executable})")
        conn.settimeout(None)
        return request, fds
    except BaseException:
        for fd in fds:
            os.close(fd)
        raise


def _run_child(request: dict, fds: list, listener: socket.socket, conns) -> None:
    """In the forked process: become the requested agent process; never returns."""
    code = 1
    try:
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGCHLD, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)
        os.setpgid(0, 0)  # its own group: a terminal's Ctrl-C reaches it once, through its client
        _set_process_name(request["argv"])
        listener.close()
        for c in conns:
            c.close()
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = list(request["argv"])
        module = importlib.import_module(request["module"])
        code = module.main(list(request["argv"]))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:  # noqa: BLE001 - the agent process's last word, as Python would print it
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(int(code or 0) & 0xFF)


def _set_process_name(argv) -> None:
    """Name the forked process after its agent in ``top`` and ``ps -o comm`` (its command line stays the
    server's): ``agent:<name>`` from ``name:=`` or the container's first name, 15 bytes at most."""
    words = list(argv)
    name = next((w.split(":=", 1)[1] for w in words if w.startswith("name:=")), None)
    if name is None and len(words) > 1 and not words[1].startswith("-"):
        name = words[1]
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, f"agent:{name or '?'}".encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):  # not Linux: the name stays the server's
        pass


def _status(wait_status: int) -> int:
    """The exit code, or minus the signal that killed the process."""
    if os.WIFSIGNALED(wait_status):
        return -os.WTERMSIG(wait_status)
    return os.waitstatus_to_exitcode(wait_status)


def serve(path: str, idle_exit_s: float = 600.0) -> int:
    """Preload, listen on ``path`` and fork agents until SIGTERM/SIGINT or ``idle_exit_s`` without any."""
    stop = {"why": None}

    def on_signal(signum, _frame):
        stop["why"] = signal.Signals(signum).name

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    t0 = time.monotonic()
    preload()
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    tmp = f"{path}.{os.getpid()}.tmp"
    listener.bind(tmp)
    os.chmod(tmp, 0o600)
    listener.listen(64)
    os.replace(tmp, path)  # the socket appears only now: a client that finds it finds the server ready
    print(f"preload: ready after {time.monotonic() - t0:.2f} s (pid {os.getpid()}, {path})", file=sys.stderr,
          flush=True)
    sel = selectors.DefaultSelector()
    sel.register(listener, selectors.EVENT_READ)
    children: dict[int, socket.socket] = {}  # agent pid -> its client's connection
    kill_at: dict[int, float] = {}  # agent pid -> when it gets SIGKILL
    idle_since = time.monotonic()
    started = 0
    try:
        while stop["why"] is None:
            for key, _ in sel.select(timeout=_TICK_S):
                if key.fileobj is listener:
                    started += _accept(listener, sel, children)
                else:  # a client's connection readable: it went away (it sends nothing after its request)
                    pid = key.data
                    sel.unregister(key.fileobj)
                    if pid in children and pid not in kill_at:
                        _signal(pid, signal.SIGTERM)
                        kill_at[pid] = time.monotonic() + KILL_AFTER_S
            _reap(children, kill_at, sel)
            now = time.monotonic()
            for pid, at in list(kill_at.items()):
                if now >= at and pid in children:
                    _signal(pid, signal.SIGKILL)
                    kill_at[pid] = now + 3600.0
            if children:
                idle_since = now
            elif now - idle_since >= idle_exit_s:
                stop["why"] = f"idle for {idle_exit_s:g} s"
        _stop_all(children, kill_at, sel)
    finally:
        listener.close()
        try:
            os.unlink(path)
        except OSError:
            pass
    print(f"preload: {stop['why']}: stopping; {started} agent process(es) started", file=sys.stderr, flush=True)
    return 0


def _accept(listener: socket.socket, sel, children: dict) -> bool:
    """Take one client's request and fork its agent (registered in ``children`` and ``sel``); True if an
    agent was started, False if the request was refused or the client gone."""
    try:
        conn, _ = listener.accept()
    except OSError:
        return False
    try:
        request, fds = _read_request(conn)
    except (ValueError, OSError, json.JSONDecodeError) as exc:
        _refuse(conn, str(exc))
        return False
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        _run_child(request, fds, listener, list(children.values()) + [conn])
    for fd in fds:
        os.close(fd)
    try:  # the child sets its own group too; set here as well, before its pid is told, so no one sees it in ours
        os.setpgid(pid, pid)
    except OSError:  # it set it first, or already exec'd/exited: either way not ours to set
        pass
    children[pid] = conn
    try:
        conn.sendall(PID + _INT.pack(pid))
    except OSError:
        pass
    sel.register(conn, selectors.EVENT_READ, pid)
    return True


def _stop_all(children: dict, kill_at: dict, sel) -> None:
    """SIGTERM every agent still running, SIGKILL those left after :data:`KILL_AFTER_S`, reap them all."""
    deadline = time.monotonic() + KILL_AFTER_S
    for pid in children:
        _signal(pid, signal.SIGTERM)
    while children and time.monotonic() < deadline:
        _reap(children, kill_at, sel)
        time.sleep(_TICK_S / 2)
    for pid in list(children):
        _signal(pid, signal.SIGKILL)
    while children:
        _reap(children, kill_at, sel, block=True)


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def _reap(children: dict, kill_at: dict, sel, block: bool = False) -> None:
    while children:
        try:
            pid, wait_status = os.waitpid(-1, 0 if block else os.WNOHANG)
        except ChildProcessError:
            children.clear()
            return
        if pid == 0:
            return
        conn = children.pop(pid, None)
        kill_at.pop(pid, None)
        if conn is not None:
            try:
                sel.unregister(conn)
            except (KeyError, ValueError):
                pass
            try:
                conn.sendall(EXITED + _INT.pack(_status(wait_status)))
            except OSError:
                pass
            conn.close()
        if block:
            return


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="agent_preload", description=__doc__.splitlines()[0])
    ap.add_argument("socket", help="path of the Unix socket to create (its directory should be private)")
    ap.add_argument("--idle-exit-s", type=float, default=600.0,
                    help="exit after this many seconds with no agent running (default 600)")
    args = ap.parse_args(argv)
    if os.path.exists(args.socket):
        print(f"error: preload: socket: {args.socket} exists (another server?)", file=sys.stderr)
        return 2
    if args.idle_exit_s <= 0:
        print(f"error: preload: --idle-exit-s: must be > 0, got {args.idle_exit_s:g}", file=sys.stderr)
        return 2
    return serve(args.socket, args.idle_exit_s)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
