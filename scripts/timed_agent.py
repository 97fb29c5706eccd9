#!/usr/bin/env python3
"""Run an agent process with CPU timers around its callbacks (for scripts/profile_agent.py).

    python scripts/timed_agent.py OUT.jsonl MODULE [ARGS...]

``MODULE`` is ``furniture_dsm.ros.agent_node`` or ``furniture_dsm.ros.agent_container``; its
``main()`` runs with ``ARGS``. Before the nodes are built, the functions of :data:`TIMED` are
wrapped with timers of the calling thread's CPU time (``time.thread_time_ns``: only CPU, never
waiting), counted exclusively (a wrapped function called inside another is taken out of its
caller). Each SIGUSR1 appends one JSON line to ``OUT.jsonl``: the monotonic time, the totals
``name -> [exclusive CPU ns, calls]`` and the CPU seconds of every thread of the process by name
(``/proc/self/task``), so that two snapshots give a window's breakdown. What is left of the main
thread outside every timer is the executor (rclpy's C++ EventsExecutor: waiting, taking messages,
calling into Python). A timer costs about half a microsecond per call.
rclpy's logger is not wrapped (it identifies its call sites by stack frames): logging is counted
in the callback that logs.
"""

from __future__ import annotations

import importlib
import json
import os
import signal
import sys
import time
from collections import defaultdict
from pathlib import Path

#: (module, class or None, attribute, category); missing ones are skipped (other code versions).
TIMED = (
    ("furniture_dsm.ros.agent_node", "AgentNode", "_on_peer_odom", "peer odometry callbacks"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_ward_state", "ward state (the neighbours' states)"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_on_own_odom", "own odometry callback"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_on_peer_description", "peer descriptions"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_try_answer", "answering (responder, urgency, health)"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_on_watchdog", "watchdog timer"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_discover", "graph scan and policing (timer)"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_publish_diagnostics", "diagnostics"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_maybe_publish_priority", "descriptions (yield-hdsm urgency)"),
    ("furniture_dsm.ros.agent_node", None, "decide", "snapshot and limits (decide)"),
    ("furniture_dsm.ros.agent_answer", None, "decide", "snapshot and limits (decide)"),  # since the split
    ("furniture_dsm.agent.decision", None, "compute_twists", "control law (compute_twists)"),
    ("furniture_dsm.agent.decision", None, "_decision_kernel", "control law, compiled path (snapshot, law, limits)"),
    ("furniture_dsm.ros.convert", None, "odometry_checked_cdr", "odometry parsing and checks"),
    ("furniture_dsm.ros.peers", "PeerInbox", "drain", "ward state (the neighbours' states)"),
    ("furniture_dsm.ros.peers", "PeerInbox", "take_all", "peer odometry callbacks"),
    # the answering's parts (each its own row, out of "answering")
    ("furniture_dsm.ros.agent_node", "AgentNode", "_ready_to_answer", "answering: ready (responder, walls)"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_drain_descriptions", "answering: descriptions drained"),
    ("furniture_dsm.agent.health", "AgentHealth", "answered", "answering: health"),
    ("furniture_dsm.agent.progress", "UrgencyTracker", "update", "answering: urgency"),
    ("furniture_dsm.agent.operator", "OperatorInput", "goal", "answering: operator's goal"),
    ("furniture_dsm.agent.latency", "CommandHistory", "sent", "answering: command history"),
    ("furniture_dsm.agent.responder", "Responder", "answered", "answering: responder"),
    ("rclpy.publisher", "Publisher", "get_subscription_count", "answering: subscription count"),
    # the ward state's parts
    ("furniture_dsm.ros.identity", "IdentifiedSubscription", "take_all", "taking messages (rcl_take)"),
    ("furniture_dsm.agent.neighbours", "PeerTable", "observe_ward", "ward state: the table's update"),
    ("furniture_dsm.ros.agent_inputs", None, "shared_ward_state", "ward state: parse (once per container)"),
    ("furniture_dsm.ros.agent_node", "AgentNode", "_from_state_source", "ward state and odometry: publisher check"),
)
PUBLISH_CATEGORY = "publishing: {}"

_thread_ns = time.thread_time_ns
TOTALS: dict = defaultdict(lambda: [0, 0])
_STACK: list = []


def timed(name: str, fn):
    """``fn`` with its exclusive CPU time and calls added to ``TOTALS[name]`` (``name`` may be a
    callable of the arguments)."""

    def wrapper(*args, **kwargs):
        t0 = _thread_ns()
        _STACK.append(0)
        try:
            return fn(*args, **kwargs)
        finally:
            dt = _thread_ns() - t0
            child = _STACK.pop()
            entry = TOTALS[name(*args) if callable(name) else name]
            entry[0] += dt - child
            entry[1] += 1
            if _STACK:
                _STACK[-1] += dt

    wrapper.__wrapped__ = fn
    return wrapper


def _topic_kind(publisher, *_args) -> str:
    return PUBLISH_CATEGORY.format(publisher.topic_name.rsplit("/", 1)[-1])


def install() -> None:
    """Wrap every function of :data:`TIMED` that exists, and ``rclpy.publisher.Publisher.publish``."""
    for module_name, cls_name, attr, category in TIMED:
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue
        owner = getattr(module, cls_name, None) if cls_name else module
        if owner is None or not hasattr(owner, attr):
            continue
        setattr(owner, attr, timed(category, getattr(owner, attr)))
    from rclpy.publisher import Publisher

    Publisher.publish = timed(_topic_kind, Publisher.publish)


def _threads() -> dict:
    out: dict = {}
    tick = os.sysconf("SC_CLK_TCK")
    for tid in os.listdir("/proc/self/task"):
        base = Path(f"/proc/self/task/{tid}")
        try:
            name = (base / "comm").read_text().strip()
            f = (base / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[name] = out.get(name, 0.0) + (int(f[11]) + int(f[12])) / tick
    return out


def main() -> int:
    out, module_name, args = sys.argv[1], sys.argv[2], sys.argv[3:]

    def snapshot(signum, frame) -> None:  # noqa: ARG001 - signal handler signature
        with open(out, "a") as f:
            f.write(json.dumps({"t": time.monotonic(), "timers": {k: list(v) for k, v in TOTALS.items()},
                                "threads": _threads()}) + "\n")

    signal.signal(signal.SIGUSR1, snapshot)
    install()
    module = importlib.import_module(module_name)
    return module.main([module_name, *args])


if __name__ == "__main__":
    sys.exit(main())
