"""The simulator's word on the run: ``/furniture_sim/run`` (std_msgs/String, latched).

``running`` once the run has started, ``ended: <reason>`` once it has ended (``converged``,
``max_steps``, ``shutdown``, ...). An agent whose simulator says the run ended stops on purpose (one
zero command, no watchdog stop, no ERROR) and says in its ``/diagnostics`` how many commands it
sent in the run (``run_commands``). The simulator keeps its bag open until it has received that many
from every live agent (or ``end_drain_s`` passed), so the bag holds every command of the run and an
agent's count at exit is the bag's plus its shutdown zero.

The agents take it only from the node that publishes their own odometry (the simulator).
"""

from __future__ import annotations

from typing import Optional

from .names import RUN_TOPIC  # (named with the ward's other names: see __all__)

__all__ = ["RUN_TOPIC", "RUNNING", "ended_text", "parse_run"]

RUNNING = "running"
_ENDED = "ended: "


def ended_text(reason: str) -> str:
    """The text that says the run ended for ``reason``."""
    return f"{_ENDED}{reason}"


def parse_run(text: str) -> Optional[str]:
    """None for a running run, the reason for an ended one; ValueError for anything else."""
    if text == RUNNING:
        return None
    if text.startswith(_ENDED) and len(text) > len(_ENDED):
        return text[len(_ENDED):]
    raise ValueError(f"expected {RUNNING!r} or {_ENDED!r}<reason>, got {text[:80]!r}")
