#!/usr/bin/env python3
"""ROS 2 discovery on loopback (on demand, not CI): N participants, Fast DDS simple discovery vs discovery server.

    source scripts/_env.sh && python scripts/discovery_test.py [--sizes 10,30,100] [--mode simple,server,multicast]
        [--idle 10] [--timeout 300] [--json F] [--markdown F]

For every size N and mode, starts N separate Python processes (this script in its ``participant`` role),
each an rclpy node ``/bed<K>/agent`` that publishes a latched ``/bed<K>/description``
(std_msgs/String, reliable, transient local, depth 1: the agents' LATCHED_QOS) and a
``/bed<K>/odom`` (nav_msgs/Odometry, reliable, volatile, depth 10: STATE_QOS), and finds its peers
the way the agents do (furniture_dsm.ros.graph.GraphWatcher.agents): every ``--scan-period`` s it
asks ``get_topic_names_and_types()`` for ``/<x>/description`` topics of the description type that
have a publisher, subscribes to each new one, and once a peer's description arrived subscribes to
its odometry. A participant has discovered the swarm when it has received all N-1 descriptions
and each of its N-1 odometry subscriptions is matched to a publisher; it then writes the time.

Measured per run (a run that does not complete within ``--timeout`` is reported as failed, never
with a time):

- discovery time: from the spawn of the last process (and, second column, from the moment its
  node existed) until the last participant has discovered the swarm;
- discovery traffic: bytes and packets received on the loopback interface (/proc/net/dev ``lo``)
  from the first spawn until complete discovery, then per second over a ``--idle`` s steady
  window in which nobody publishes. Fast DDS carries user data between processes of one host over
  shared memory; what crosses ``lo`` is the UDP metatraffic (participant announcements, endpoint
  discovery, and in server mode the traffic to and from the server). When this process may create
  a network namespace (root), every run happens in a fresh one whose ``lo`` nothing else uses, so
  the counters hold this run's traffic only; otherwise the host's ``lo`` is read (and other
  traffic on it is counted too; the report says which);
- UDP datagrams dropped because the receiving socket's buffer was full (RcvbufErrors of
  /proc/self/net/snmp; the namespace's own counters when isolated, else the host's);
- CPU seconds (utime + stime from /proc/<pid>/stat) of all participants from the moment each node
  existed until complete discovery (the Python and rclpy start-up before it is reported apart),
  of the discovery server, and per second in the steady window; and the rest of the machine's busy
  CPU over the discovery window (/proc/stat minus ours, in cores), since the machine may be shared.

Each run has a ROS_DOMAIN_ID of its own in 200..230, held by a lock file shared with
run_scenario.sh (``$TMPDIR/furniture_dsm_domains``), and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
Server mode starts ``fastdds discovery -i 0 -l 127.0.0.1 -p <free port>`` and gives the
participants ROS_DISCOVERY_SERVER=127.0.0.1:<port> and ROS_SUPER_CLIENT=TRUE: a plain discovery
client learns only the endpoints matching its own topics, so ``get_topic_names_and_types()`` would
never show a peer's description before one subscribed to it. Multicast mode (only in a private network
namespace, whose sole interface is lo) uses ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: simple discovery
with multicast announcements, as between machines. Every process runs in its own process
group and is stopped (SIGTERM, then SIGKILL after a grace period) at the end of its run; the script
then checks that no process carrying the run's marker is left. Exit 0 when every run completed.
"""

from __future__ import annotations

import argparse
import ctypes
import fcntl
import glob
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Optional

#: simple: Fast DDS simple discovery as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST sets it up (unicast to
#: the first 32 participant ports of 127.0.0.1); server: a discovery server; multicast: simple discovery
#: with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (multicast announcements, as between machines), only in a
#: private network namespace whose sole interface is lo, so that nothing can leave the machine.
MODES = ("simple", "server", "multicast")
#: ROS_DOMAIN_IDs of this script: run_scenario.sh's range (102..230) ends here and the tests use 1..101;
#: the shared lock directory keeps a concurrent run_scenario.sh off a domain in use.
DOMAIN_RANGE = range(200, 231)
DOMAIN_LOCK_DIR = Path(os.environ.get("TMPDIR", "/tmp")) / "furniture_dsm_domains"
#: The agents' description type is furniture_msgs/AgentDescription; a String stands in (same QoS).
DESCRIPTION_TYPE = "std_msgs/msg/String"
#: The agents' default discovery_period_s (agent/config.py): how often the graph is scanned.
SCAN_PERIOD_S = 0.5
#: Environment variable marking every process of one run, to find strays after the run.
MARKER_ENV = "FURNITURE_DISCOVERY_TEST_RUN"
#: Seconds between a SIGTERM and the SIGKILL of a process group that is still alive: at least
#: STOP_GRACE_S, and STOP_GRACE_PER_PROCESS_S per process (100 overloaded ones take a while to leave).
STOP_GRACE_S = 10.0
STOP_GRACE_PER_PROCESS_S = 0.3
#: Seconds the discovery server may take to say it is running.
SERVER_START_S = 15.0
POLL_S = 0.1
PROGRESS_S = 5.0
CLONE_NEWNET = 0x40000000
SIOCGIFFLAGS, SIOCSIFFLAGS, IFF_UP = 0x8913, 0x8914, 0x1
CLK_TCK = os.sysconf("SC_CLK_TCK")

__all__ = ["main", "run_once", "participant_main", "lo_counters", "udp_counters", "busy_cpu_s", "process_cpu_s"]


def log(msg: str) -> None:
    print(f"[discovery_test {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
# participant role (one process per agent)
# ---------------------------------------------------------------------------------------------

def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


def own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def participant_main(index: int, n: int, out: Path, scan_period_s: float, odom_hz: float) -> int:
    """One participant: node ``/bed<index>/agent``; writes ready/<index>.json and done/<index>.json under ``out``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String

    # The agents' LATCHED_QOS and STATE_QOS (furniture_dsm/ros/qos.py), spelt out so that this
    # process does not import the control law (numba) only to start.
    latched = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    state = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
    me = f"bed{index}"
    others = {f"bed{k}" for k in range(n)} - {me}

    def stop(_signum, _frame):
        raise SystemExit(0)

    # Our own handlers, not rclpy's: rclpy's would invalidate the context under a running scan
    # (an RCLError traceback); SystemExit leaves the executor between callbacks.
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("agent", namespace=f"/{me}")
    desc_pub = node.create_publisher(String, f"/{me}/description", latched)
    odom_pub = node.create_publisher(Odometry, f"/{me}/odom", state)
    desc_pub.publish(String(data=f"{me}: rectangle 2.0 x 0.9 m, margin 0.1 m"))
    write_json_atomic(out / "ready" / f"{index}.json", {"t": time.time(), "cpu_s": own_cpu_s(), "pid": os.getpid()})

    desc_subs: dict = {}
    odom_subs: dict = {}
    described: set = set()
    state_ = {"graph_t": None, "done": False, "last": None}

    def on_description(name: str, _msg) -> None:
        if name in described:
            return
        described.add(name)
        odom_subs[name] = node.create_subscription(Odometry, f"/{name}/odom", lambda _m: None, state)

    def scan() -> None:
        present = set()
        for topic, types in node.get_topic_names_and_types():
            parts = topic.split("/")
            if len(parts) == 3 and parts[2] == "description" and parts[1] != me and DESCRIPTION_TYPE in types:
                if node.count_publishers(topic) > 0:
                    present.add(parts[1])
        for name in sorted(present - set(desc_subs)):
            desc_subs[name] = node.create_subscription(
                String, f"/{name}/description", lambda m, nm=name: on_description(nm, m), latched)
        now = time.time()
        if state_["graph_t"] is None and others <= present:
            state_["graph_t"] = now
        matched = sum(1 for s in odom_subs.values() if s.get_publisher_count() > 0)
        progress = (len(present & others), len(described), matched)
        if progress != state_["last"]:
            state_["last"] = progress
            write_json_atomic(out / "progress" / f"{index}.json",
                              {"graph": progress[0], "described": progress[1], "odom_matched": progress[2]})
        if not state_["done"] and state_["graph_t"] is not None and described >= others and matched == len(others):
            state_["done"] = True
            write_json_atomic(out / "done" / f"{index}.json",
                              {"t": now, "graph_t": state_["graph_t"], "cpu_s": own_cpu_s()})

    node.create_timer(scan_period_s, scan)
    if odom_hz > 0:
        node.create_timer(1.0 / odom_hz, lambda: odom_pub.publish(Odometry()))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (SystemExit, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------------------------------
# measurement role
# ---------------------------------------------------------------------------------------------

def enter_private_netns() -> bool:
    """Move this process into a new network namespace with ``lo`` up; False if not permitted.

    Must be called while the process has a single thread (unshare(CLONE_NEWNET) applies to the caller).
    """
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        flags = struct.unpack("16sh", fcntl.ioctl(s, SIOCGIFFLAGS, struct.pack("16sh", b"lo", 0)))[1]
        fcntl.ioctl(s, SIOCSIFFLAGS, struct.pack("16sh", b"lo", flags | IFF_UP))
    return True


def enable_loopback_multicast() -> None:
    """Let multicast flow on the private namespace's lo (MULTICAST flag, 224.0.0.0/4 routed to lo)."""
    for cmd in (["ip", "link", "set", "lo", "multicast", "on"], ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"]):
        try:
            done = subprocess.run(cmd, capture_output=True, text=True)
        except FileNotFoundError:
            raise SystemExit("error: --mode multicast: needs the ip command (iproute2)")
        if done.returncode != 0:
            raise SystemExit(f"error: --mode multicast: {' '.join(cmd)}: {done.stderr.strip()}")


def lo_counters() -> tuple[int, int]:
    """(bytes, packets) received on ``lo`` so far, in this process's network namespace."""
    for line in Path("/proc/self/net/dev").read_text().splitlines():
        name, _, rest = line.partition(":")
        if name.strip() == "lo":
            fields = rest.split()
            return int(fields[0]), int(fields[1])
    raise RuntimeError("/proc/self/net/dev: no 'lo' interface")


def udp_counters() -> dict[str, int]:
    """UDP counters of this network namespace (/proc/self/net/snmp): InDatagrams, NoPorts (datagrams to
    a port nobody listens on) and RcvbufErrors (dropped: the receiving socket's buffer was full)."""
    lines = [line.split() for line in Path("/proc/self/net/snmp").read_text().splitlines() if line.startswith("Udp:")]
    table = dict(zip(lines[0][1:], (int(x) for x in lines[1][1:])))
    return {k: table[k] for k in ("InDatagrams", "NoPorts", "RcvbufErrors")}


def busy_cpu_s() -> float:
    """CPU s the whole machine's processes spent so far (/proc/stat: user, nice, system; not idle, iowait,
    steal, or irq/softirq, which no process is charged with), summed over all cores."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()
    user, nice, system = (int(x) for x in fields[1:4])
    return (user + nice + system) / CLK_TCK


def process_cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` (all its threads) in s; 0.0 if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return 0.0
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def group_pids(pgid: int) -> list[int]:
    """Pids of the processes in process group ``pgid``."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[2]) == pgid:
            pids.append(int(d.name))
    return pids


def marked_pids(marker: str) -> list[int]:
    """Pids of live (non-zombie) processes whose environment carries ``MARKER_ENV=marker``."""
    needle = f"{MARKER_ENV}={marker}".encode()
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            if needle in (d / "environ").read_bytes().split(b"\0"):
                stat = (d / "stat").read_text()
                if stat[stat.rindex(")") + 2] != "Z":
                    found.append(int(d.name))
        except OSError:
            continue
    return found


def lock_domain():
    """(domain_id, open lock file) of a free ROS_DOMAIN_ID in DOMAIN_RANGE (flock held until closed)."""
    DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAIN_RANGE)
    for k in range(len(DOMAIN_RANGE)):
        domain = DOMAIN_RANGE[(start + k) % len(DOMAIN_RANGE)]
        f = open(DOMAIN_LOCK_DIR / f"{domain}.lock", "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        return domain, f
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1} "
                       f"(locks in {DOMAIN_LOCK_DIR})")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fastdds_command() -> Optional[Path]:
    """The venv's ``fastdds`` tool, or None if it (or the fast-discovery-server it calls) is missing."""
    bindir = Path(sys.executable).parent
    tool, server = bindir / "fastdds", bindir / "fast-discovery-server"
    return tool if tool.exists() and server.exists() else None


def fastdds_library_path() -> str:
    """LD_LIBRARY_PATH for fast-discovery-server: the wheels keep libfastrtps in <venv>/lib and
    its vendored tinyxml2/openssl in site-packages/ros_*.libs, where the binary's RPATH does not look."""
    dirs = [str(Path(sys.prefix) / "lib")]
    dirs += sorted(glob.glob(os.path.join(sysconfig.get_paths()["purelib"], "ros_fastrtps*.libs")))
    old = os.environ.get("LD_LIBRARY_PATH")
    return os.pathsep.join(dirs + ([old] if old else []))


class Run:
    """The processes of one run; :meth:`stop` ends them all."""

    def __init__(self) -> None:
        self.server: Optional[subprocess.Popen] = None
        self.participants: list[subprocess.Popen] = []

    def all(self) -> list[subprocess.Popen]:
        return ([self.server] if self.server else []) + self.participants

    def stop(self) -> list[str]:
        """SIGTERM every process group, SIGKILL the survivors after the grace period; problems as strings."""
        problems, killed = [], []
        procs = self.participants + ([self.server] if self.server else [])  # the server last
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        grace = max(STOP_GRACE_S, STOP_GRACE_PER_PROCESS_S * len(procs))
        deadline = time.monotonic() + grace
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                killed.append(p.pid)
        for p in procs:
            try:  # the group too: a child of the process (fastdds -> fast-discovery-server)
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            if p.poll() is None:
                p.wait(timeout=STOP_GRACE_S)
        if killed:
            problems.append(f"{len(killed)} processes still there {grace:g} s after SIGTERM, killed: {killed}")
            problems.append(clean_shm())
        return problems


def clean_shm() -> str:
    """Remove the Fast DDS shared-memory segments that no live process holds (a SIGKILL leaves them)."""
    tool = fastdds_command()
    if tool is None:
        return "fastdds not found: shared-memory segments of killed processes left in /dev/shm"
    done = subprocess.run([str(tool), "shm", "clean"], capture_output=True, text=True)
    return f"fastdds shm clean: rc {done.returncode} {done.stdout.strip()} {done.stderr.strip()}".strip()


def read_jsons(d: Path) -> dict[int, dict]:
    out = {}
    for f in d.glob("*.json"):
        try:
            out[int(f.stem)] = json.loads(f.read_text())
        except (ValueError, OSError):
            continue  # being replaced right now: read next time
    return out


def tail(path: Path, lines: int = 5) -> str:
    try:
        return " | ".join(path.read_text(errors="replace").strip().splitlines()[-lines:])
    except OSError:
        return "<no log>"


def run_once(n: int, mode: str, *, idle_s: float, timeout_s: float, scan_period_s: float, odom_hz: float,
             isolated: bool, server_address: Optional[str] = None, super_client: bool = True) -> dict:
    """One measurement; a dict (see the module docstring). ``complete`` False with ``error`` on failure.

    ``server_address`` (server mode only, for tests): give the participants this ROS_DISCOVERY_SERVER
    and start no server, e.g. to check that a missing server makes the run fail. ``super_client``
    False: plain discovery clients (ROS_SUPER_CLIENT unset).
    """
    result: dict = {"n": n, "mode": mode, "complete": False, "isolated_netns": isolated,
                    "loadavg_before": [round(x, 2) for x in os.getloadavg()], "scan_period_s": scan_period_s,
                    "odom_hz": odom_hz}
    marker = uuid.uuid4().hex
    domain, lock = lock_domain()
    result["domain_id"] = domain
    run = Run()
    tmp = Path(tempfile.mkdtemp(prefix=f"discovery_{mode}_{n}_"))
    for sub in ("ready", "done", "progress", "logs"):
        (tmp / sub).mkdir()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET" if mode == "multicast" else "LOCALHOST",
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONUNBUFFERED="1", **{MARKER_ENV: marker})
    for var in ("ROS_DISCOVERY_SERVER", "ROS_SUPER_CLIENT", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
        env.pop(var, None)
    tag = f"[n={n} {mode}]"
    try:
        if mode == "server":
            if server_address is None:
                tool = fastdds_command()
                if tool is None:
                    raise RuntimeError(f"fastdds / fast-discovery-server not found next to {sys.executable}")
                port = free_udp_port()
                server_address = f"127.0.0.1:{port}"
                server_log = tmp / "logs" / "server.log"
                run.server = subprocess.Popen(
                    [str(tool), "discovery", "-i", "0", "-l", "127.0.0.1", "-p", str(port)],
                    env=dict(env, LD_LIBRARY_PATH=fastdds_library_path()), stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, text=True, start_new_session=True)
                wait_server(run.server, server_log)
                result["server"] = server_address
            env["ROS_DISCOVERY_SERVER"] = server_address
            if super_client:
                env["ROS_SUPER_CLIENT"] = "TRUE"
            result["super_client"] = super_client
        lo0, udp0, busy0 = lo_counters(), udp_counters(), busy_cpu_s()
        t_first = time.time()
        for k in range(n):
            logf = open(tmp / "logs" / f"{k}.log", "w")
            run.participants.append(subprocess.Popen(
                [sys.executable, os.path.abspath(__file__), "participant", "--index", str(k), "--count", str(n),
                 "--out", str(tmp), "--scan-period", str(scan_period_s), "--odom-hz", str(odom_hz)],
                env=env, stdin=subprocess.DEVNULL, stdout=logf, stderr=subprocess.STDOUT, start_new_session=True))
            logf.close()
        t_last = time.time()
        result["spawn_s"] = round(t_last - t_first, 3)
        log(f"{tag} domain {domain}: spawned {n} participants in {t_last - t_first:.1f} s")

        deadline = time.monotonic() + timeout_s
        next_progress = time.monotonic() + PROGRESS_S
        while True:
            done = read_jsons(tmp / "done")
            if len(done) == n:
                break
            dead = [(k, p.returncode) for k, p in enumerate(run.participants) if p.poll() is not None]
            if dead:
                k, rc = dead[0]
                raise RuntimeError(f"participant bed{k} exited with {rc} before discovery was complete: "
                                   f"{tail(tmp / 'logs' / f'{k}.log')}")
            if run.server is not None and run.server.poll() is not None:
                raise RuntimeError(f"discovery server exited with {run.server.returncode}: "
                                   f"{tail(tmp / 'logs' / 'server.log')}")
            if time.monotonic() > deadline:
                lo_f, udp_f = lo_counters(), udp_counters()
                result["until_failure"] = {
                    "s": round(time.time() - t_first, 1), "bytes": lo_f[0] - lo0[0], "packets": lo_f[1] - lo0[1],
                    "udp_rcvbuf_drops": udp_f["RcvbufErrors"] - udp0["RcvbufErrors"],
                    "udp_no_port": udp_f["NoPorts"] - udp0["NoPorts"]}
                raise RuntimeError(f"discovery incomplete after {timeout_s:g} s: {progress_text(tmp, n)}")
            if time.monotonic() >= next_progress:
                log(f"{tag} {progress_text(tmp, n)}")
                next_progress += PROGRESS_S
            time.sleep(POLL_S)
        lo1, udp1, busy1, t1 = lo_counters(), udp_counters(), busy_cpu_s(), time.time()
        cpu1 = {p.pid: process_cpu_s(p.pid) for p in run.participants}
        server_cpu1 = server_cpu_s(run)
        ours = sum(cpu1.values()) + server_cpu1
        ready = read_jsons(tmp / "ready")
        t_done = max(d["t"] for d in done.values())
        t_last_ready = max(r["t"] for r in ready.values())
        result.update(
            discovery_s=round(t_done - t_last, 3),
            discovery_from_last_node_s=round(t_done - t_last_ready, 3),
            graph_s=round(max(d["graph_t"] for d in done.values()) - t_last, 3),
            last_node_up_s=round(t_last_ready - t_last, 3),
            discovery_bytes=lo1[0] - lo0[0], discovery_packets=lo1[1] - lo0[1],
            startup_cpu_s=round(sum(r["cpu_s"] for r in ready.values()), 2),
            discovery_cpu_s=round(sum(cpu1.values()) - sum(r["cpu_s"] for r in ready.values()), 2),
            server_discovery_cpu_s=round(server_cpu1, 2) if run.server else None,
            discovery_udp_datagrams=udp1["InDatagrams"] - udp0["InDatagrams"],
            discovery_udp_rcvbuf_drops=udp1["RcvbufErrors"] - udp0["RcvbufErrors"],
            discovery_udp_no_port=udp1["NoPorts"] - udp0["NoPorts"],
            # The rest of the machine (the other engineer's tests) over the same window, in cores.
            others_cores=round(max(0.0, busy1 - busy0 - ours) / (t1 - t_first), 2),
        )
        log(f"{tag} complete: {result['discovery_s']:.2f} s after the last spawn, "
            f"{result['discovery_bytes']} B / {result['discovery_packets']} packets on lo; "
            f"steady window {idle_s:g} s")

        t0 = time.monotonic()
        time.sleep(idle_s)
        lo2, udp2 = lo_counters(), udp_counters()
        dt = time.monotonic() - t0
        dead = [k for k, p in enumerate(run.participants) if p.poll() is not None]
        if dead:
            raise RuntimeError(f"participants {dead} exited during the steady window")
        cpu2 = sum(process_cpu_s(p.pid) for p in run.participants)
        result.update(
            steady_window_s=round(dt, 2),
            steady_bytes_per_s=round((lo2[0] - lo1[0]) / dt, 1),
            steady_packets_per_s=round((lo2[1] - lo1[1]) / dt, 1),
            steady_udp_rcvbuf_drops=udp2["RcvbufErrors"] - udp1["RcvbufErrors"],
            steady_cpu_per_s=round((cpu2 - sum(cpu1.values()) + server_cpu_s(run) - server_cpu1) / dt, 3),
        )
        result["complete"] = True
    except (RuntimeError, OSError) as exc:
        result["error"] = str(exc)
        log(f"{tag} FAILED: {exc}")
    finally:
        result["pids"] = [p.pid for p in run.all()]
        problems = run.stop()
        strays = marked_pids(marker)
        settle = time.monotonic() + STOP_GRACE_S
        while strays and time.monotonic() < settle:  # a SIGKILLed process may take a moment to go
            time.sleep(POLL_S)
            strays = marked_pids(marker)
        for pid in strays:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if strays:
            problems.append(f"stray processes {strays} after the stop: killed")
        if problems:
            result["stop_problems"] = problems
            log(f"{tag} stop: {'; '.join(problems)}")
        lock.close()
        if result["complete"] and not problems:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            result["logs"] = str(tmp)
    return result


def wait_server(server: subprocess.Popen, log_path: Path) -> None:
    """Wait for fastdds to print that the server runs; copy its output to ``log_path`` meanwhile."""
    running = threading.Event()
    logf = open(log_path, "w")

    def pump() -> None:
        for line in server.stdout:
            logf.write(line)
            logf.flush()
            if "Server is running" in line:
                running.set()
        logf.close()

    threading.Thread(target=pump, daemon=True).start()
    if not running.wait(SERVER_START_S):
        raise RuntimeError(f"discovery server did not report running within {SERVER_START_S:g} s: "
                           f"{tail(log_path)}")


def server_cpu_s(run: Run) -> float:
    """CPU s of the server's process group (the fastdds wrapper and fast-discovery-server)."""
    if run.server is None:
        return 0.0
    return sum(process_cpu_s(pid) for pid in group_pids(run.server.pid))


def progress_text(tmp: Path, n: int) -> str:
    ready, done, progress = read_jsons(tmp / "ready"), read_jsons(tmp / "done"), read_jsons(tmp / "progress")
    if progress:
        g = [p["graph"] for p in progress.values()]
        d = [p["described"] for p in progress.values()]
        seen = f"peers seen in the graph min {min(g)} max {max(g)}, descriptions received min {min(d)} max {max(d)} " \
               f"(of {n - 1}, over {len(progress)} participants)"
    else:
        seen = "no participant has seen a peer"
    return f"{len(ready)}/{n} nodes up, {len(done)}/{n} discovered all; {seen}"


def markdown_table(results: list[dict]) -> str:
    head = ("| N | mode | discovery s (from last spawn / last node up) | discovery traffic on lo | "
            "UDP drops (receive buffer full) | steady traffic on lo per s | CPU s: start-up / discovery (+ server) | "
            "steady CPU s/s | others' load (cores) | load before (1/5/15 min) |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    rows = [head]
    for r in results:
        load = " / ".join(f"{x:.2f}" for x in r["loadavg_before"])
        if not r["complete"]:
            u = r.get("until_failure")
            seen = (f"in {u['s']:g} s: {u['bytes'] / 1e6:.1f} MB, {u['packets']} pkts" if u else "")
            drops = f"{u['udp_rcvbuf_drops']}" if u else ""
            rows.append(f"| {r['n']} | {r['mode']} | FAILED: {r.get('error', '?')} | {seen} | {drops} "
                        f"| | | | | {load} |")
            continue
        server = f" (+ {r['server_discovery_cpu_s']:.2f})" if r.get("server_discovery_cpu_s") is not None else ""
        rows.append(
            f"| {r['n']} | {r['mode']} | {r['discovery_s']:.2f} / {r['discovery_from_last_node_s']:.2f} | "
            f"{r['discovery_bytes'] / 1e6:.2f} MB, {r['discovery_packets']} pkts | {r['discovery_udp_rcvbuf_drops']} | "
            f"{r['steady_bytes_per_s'] / 1e3:.1f} kB/s, {r['steady_packets_per_s']:.0f} pkt/s | "
            f"{r['startup_cpu_s']:.1f} / {r['discovery_cpu_s']:.1f}{server} | {r['steady_cpu_per_s']:.3f} | "
            f"{r['others_cores']:.2f} | {load} |")
    return "\n".join(rows) + "\n"


def parse_list(text: str, kind, name: str, allowed=None) -> list:
    try:
        values = [kind(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"error: {name}: expected a comma-separated list, got {text!r}")
    if not values or (allowed is not None and any(v not in allowed for v in values)):
        raise SystemExit(f"error: {name}: expected values from {', '.join(map(str, allowed or ['...']))}, "
                         f"got {text!r}")
    return values


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False)
    sub = ap.add_subparsers(dest="role")
    part = sub.add_parser("participant", help="(internal) one participant process", allow_abbrev=False)
    part.add_argument("--index", type=int, required=True)
    part.add_argument("--count", type=int, required=True)
    part.add_argument("--out", type=Path, required=True)
    part.add_argument("--scan-period", type=float, default=SCAN_PERIOD_S)
    part.add_argument("--odom-hz", type=float, default=0.0)
    ap.add_argument("--sizes", default="10,30,100", help="participant counts N, comma-separated (default 10,30,100)")
    ap.add_argument("--mode", default="simple,server",
                    help="simple, server, multicast (comma-separated; default simple,server)")
    ap.add_argument("--idle", type=float, default=10.0, help="steady window after discovery, s (default 10)")
    ap.add_argument("--timeout", type=float, default=300.0,
                    help="per run: s from the last spawn until discovery must be complete (default 300)")
    ap.add_argument("--scan-period", type=float, default=SCAN_PERIOD_S,
                    help=f"graph scan period of each participant, s (default {SCAN_PERIOD_S:g}, the agents')")
    ap.add_argument("--odom-hz", type=float, default=0.0,
                    help="odometry publishing rate of each participant, Hz (default 0: an idle swarm)")
    ap.add_argument("--no-netns", action="store_true", help="measure on the host's lo even if a private "
                                                            "network namespace could be created")
    ap.add_argument("--no-super-client", action="store_true",
                    help="server mode: plain discovery clients (they learn only endpoints matching their own)")
    ap.add_argument("--server-address", default=None, help=argparse.SUPPRESS)  # tests: a server that is not there
    ap.add_argument("--json", type=Path, default=None, help="write the results as JSON here")
    ap.add_argument("--markdown", type=Path, default=None, help="write the results table as Markdown here")
    args = ap.parse_args(argv)
    if args.role == "participant":
        return participant_main(args.index, args.count, args.out, args.scan_period, args.odom_hz)

    sizes = parse_list(args.sizes, int, "--sizes")
    if any(n < 2 for n in sizes):
        raise SystemExit(f"error: --sizes: every N must be at least 2, got {args.sizes!r}")
    modes = parse_list(args.mode, str, "--mode", MODES)
    for name in ("idle", "timeout", "scan_period"):
        if not getattr(args, name) > 0:
            raise SystemExit(f"error: --{name.replace('_', '-')}: must be > 0, got {getattr(args, name)}")
    isolated = False if args.no_netns else enter_private_netns()
    if "multicast" in modes:
        if not isolated:
            raise SystemExit("error: --mode multicast: needs a private network namespace (root, and no "
                             "--no-netns), so that multicast discovery cannot leave the machine")
        enable_loopback_multicast()
    log("private network namespace: lo counts this script's runs only" if isolated else
        "no private network namespace: the host's lo is read (other traffic on it is counted too)")
    results = []
    for n in sizes:
        for mode in modes:
            log(f"[n={n} {mode}] start; load {os.getloadavg()[0]:.2f}")
            results.append(run_once(n, mode, idle_s=args.idle, timeout_s=args.timeout,
                                    scan_period_s=args.scan_period, odom_hz=args.odom_hz, isolated=isolated,
                                    server_address=args.server_address if mode == "server" else None,
                                    super_client=not args.no_super_client))
            if args.json:  # after every run: a long campaign that fails late keeps what it measured
                args.json.write_text(json.dumps(results, indent=2) + "\n")
    table = markdown_table(results)
    if args.markdown:
        args.markdown.write_text(table)
    print(table, end="")
    failed = [f"n={r['n']} {r['mode']}" for r in results if not r["complete"]]
    if failed:
        log(f"FAILED runs: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
