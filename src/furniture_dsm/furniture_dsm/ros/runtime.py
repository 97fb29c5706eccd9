"""Process plumbing shared by the ``main()`` of every node: init, signals, the spin loop, shutdown.

:func:`run_node` is the whole tail of a node's ``main()``: init, build the node (a bad parameter:
one line ``error: ...`` and exit status 2), spin it on the process executor until it is done or a
signal arrives, then stop, clean up and shut down. :func:`run_nodes` does the same for several
nodes on one executor (a container, :mod:`furniture_dsm.ros.agent_container`).

SIGINT and SIGTERM only set a flag (:class:`StopSignals`); the spin loop checks it between
callbacks, so a callback (e.g. one writing a bag) is never cut in the middle by a
``KeyboardInterrupt``, and the ``finally`` of ``main()`` always runs: that is what leaves a bag
complete after Ctrl-C or ``kill``. rclpy's own signal handlers are therefore not installed.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
from typing import Callable, Optional, Sequence, TypeVar

import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..errors import ConfigError

__all__ = ["answer_help", "node_help", "StopSignals", "init", "make_executor", "spin_until", "run_node", "run_nodes",
           "EXECUTOR_ENV", "EXIT_CONFIG_ERROR"]

#: Exit status of a node process given a bad parameter (after one line ``error: ...``).
EXIT_CONFIG_ERROR = 2
NodeT = TypeVar("NodeT", bound=Node)

#: Environment variable choosing the executor of the node processes: ``events`` (default: rclpy's
#: C++ EventsExecutor, several times cheaper per message) or ``single`` (SingleThreadedExecutor).
EXECUTOR_ENV = "FURNITURE_EXECUTOR"

#: How often the spin loop looks at the stop flag (s): the worst-case reaction to a signal.
SPIN_PERIOD_S = 0.1


class StopSignals:
    """Turn SIGINT/SIGTERM into a flag while active (context manager; main thread only).

    ``received`` holds the name of the first signal, or None. The previous handlers are restored
    on exit. Outside the main thread (e.g. in tests) it does nothing.
    """

    def __init__(self, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)):
        self.signals = tuple(signals)
        self.received: Optional[str] = None
        self._event = threading.Event()
        self._previous: dict = {}

    def _handle(self, signum, frame) -> None:  # noqa: ARG002 - signal handler signature
        if self.received is None:
            self.received = signal.Signals(signum).name
        self._event.set()

    @property
    def stop(self) -> bool:
        return self._event.is_set()

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for s in self.signals:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()


def init(argv: Optional[Sequence[str]]) -> None:
    """``rclpy.init`` without rclpy's signal handlers (see the module docstring)."""
    rclpy.init(args=list(argv) if argv is not None else None, signal_handler_options=SignalHandlerOptions.NO)


def make_executor(context=None) -> Executor:
    """The executor of a node process (see :data:`EXECUTOR_ENV`); falls back to SingleThreadedExecutor."""
    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get(EXECUTOR_ENV, "events") == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # an rclpy without it (before Jazzy)
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin_until(executor: Executor, done: Callable[[], bool], stop: StopSignals, context=None) -> str:
    """Spin until ``done()``, a stop signal, or the context shutting down.

    Returns why it stopped: ``done``, the signal's name (``SIGINT``/``SIGTERM``) or ``shutdown``.

    First ``gc.freeze()``: everything allocated during start-up (modules, message classes, the
    scenario) leaves the cyclic collector's generations, so its full collections stay short
    instead of pausing a 20 Hz loop for milliseconds.
    """
    gc.collect()
    gc.freeze()
    context = context or rclpy.get_default_context()
    try:
        while context.ok():
            if stop.stop:
                return stop.received or "signal"
            if done():
                return "done"
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        return stop.received or "shutdown"
    return stop.received or "shutdown"


def run_nodes(argv: Optional[Sequence[str]], make_nodes: Callable[[], Sequence[NodeT]], *,
              done: Callable[[Sequence[NodeT]], bool] = lambda nodes: False,
              on_stop: Optional[Callable[[Sequence[NodeT], str], None]] = None,
              cleanup: Optional[Callable[[Sequence[NodeT]], None]] = None) -> tuple[int, Sequence[NodeT]]:
    """Run several nodes in this process on one executor (a container) until ``done(nodes)`` or
    SIGINT/SIGTERM; the tail of ``main()``.

    Parameters
    ----------
    argv : the process arguments (ROS arguments are taken from them).
    make_nodes : builds the nodes after ``rclpy.init``; a :class:`ConfigError` it raises is
        printed as one line ``error: ...`` and gives exit status :data:`EXIT_CONFIG_ERROR` (it
        destroys the nodes it built before raising).
    done : spinning ends when it returns True (checked between callbacks).
    on_stop : called with the nodes and why spinning ended (``done``, ``SIGINT``, ``SIGTERM``,
        ``shutdown``) while the context is still up (e.g. to send a last message).
    cleanup : called with the nodes in any case before they are destroyed (e.g. to close a bag).

    Returns
    -------
    (status, nodes)
        0 and the (destroyed) nodes, or :data:`EXIT_CONFIG_ERROR` and no node.
    """
    with StopSignals() as stop:
        init(argv)
        nodes: Sequence[NodeT] = ()
        try:
            try:
                nodes = list(make_nodes())
            except ConfigError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return EXIT_CONFIG_ERROR, ()
            executor = make_executor()
            for node in nodes:
                executor.add_node(node)
            try:
                why = spin_until(executor, lambda: done(nodes), stop)
            finally:
                executor.shutdown()
            if on_stop is not None:
                on_stop(nodes, why)
        finally:
            if nodes and cleanup is not None:
                cleanup(nodes)
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0, nodes


def run_node(argv: Optional[Sequence[str]], make_node: Callable[[], NodeT], *,
             done: Callable[[NodeT], bool] = lambda node: False,
             on_stop: Optional[Callable[[NodeT, str], None]] = None,
             cleanup: Optional[Callable[[NodeT], None]] = None) -> tuple[int, Optional[NodeT]]:
    """Run one node in this process until ``done(node)`` or SIGINT/SIGTERM; the tail of ``main()``
    (:func:`run_nodes` with one node).

    Parameters
    ----------
    argv : the process arguments (ROS arguments are taken from them).
    make_node : builds the node after ``rclpy.init``; a :class:`ConfigError` it raises is printed
        as one line ``error: ...`` and gives exit status :data:`EXIT_CONFIG_ERROR`.
    done : spinning ends when it returns True (checked between callbacks).
    on_stop : called with the node and why spinning ended (``done``, ``SIGINT``, ``SIGTERM``,
        ``shutdown``) while the context is still up (e.g. to send a last message).
    cleanup : called with the node in any case before it is destroyed (e.g. to close a bag).

    Returns
    -------
    (status, node)
        0 and the (destroyed) node, or :data:`EXIT_CONFIG_ERROR` and None.
    """
    status, nodes = run_nodes(argv, lambda: [make_node()], done=lambda ns: done(ns[0]),
                              on_stop=None if on_stop is None else lambda ns, why: on_stop(ns[0], why),
                              cleanup=None if cleanup is None else lambda ns: cleanup(ns[0]))
    return status, (nodes[0] if nodes else None)


def node_help(argv: Sequence[str], prog: str, usage: str, summary: str, specs) -> Optional[str]:
    """The ``--help`` text of a node executable when ``argv`` asks for it (``-h`` or ``--help`` before any
    ``--ros-args``), else None: its usage, what it does and every parameter from its specs (name, type,
    default, unit, meaning, bounds), so that asking never starts a node."""
    args = list(argv[1:])
    own = args[: args.index("--ros-args")] if "--ros-args" in args else args
    if "-h" not in own and "--help" not in own:
        return None
    lines = [f"usage: {prog} {usage}", "", summary.strip(), "",
             "parameters (--ros-args -p NAME:=VALUE, or --params-file FILE; ros2 param get/set while it runs):"]
    for spec in specs:
        default = "" if spec.default is None else repr(spec.default)
        flags = ", read-only" if spec.read_only else ""
        lines.append(f"  {spec.name} ({spec.kind}{', default ' + default if default else ''}{flags}): "
                     f"{spec.describe()}")
    return "\n".join(lines)


def answer_help(argv: Sequence[str], prog: str, usage: str, summary: str, specs) -> bool:
    """Print :func:`node_help`'s text and return True when ``argv`` asks for it (the caller exits 0)."""
    text = node_help(argv, prog, usage, summary, specs)
    if text is not None:
        print(text)
    return text is not None
