"""Every executable answers --help with what it does and its parameters, and starts nothing (issue 25:
``sim_node --help`` started the ward and failed 60 s later; ``agent_node --help`` printed a parameter
error)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from furniture_dsm.agent.config import AGENT_PARAMETERS
from furniture_dsm.ros.ward_relay import RELAY_PARAMETERS
from furniture_sim.node.config import SIM_PARAMETERS
from furniture_sim.node.foxglove_bridge import BRIDGE_PARAMETERS


@pytest.mark.parametrize("module, specs", [
    ("furniture_dsm.ros.agent_node", AGENT_PARAMETERS),
    ("furniture_dsm.ros.agent_container", AGENT_PARAMETERS),
    ("furniture_dsm.ros.ward_relay", RELAY_PARAMETERS),
    ("furniture_sim.node.sim_node", SIM_PARAMETERS),
    ("furniture_sim.node.foxglove_bridge", BRIDGE_PARAMETERS),
    ("furniture_dsm.ros.spawn", ()),
    ("furniture_dsm.ros.preload", ()),
])
def test_help_lists_every_parameter_and_starts_nothing(module, specs, ros_domain):
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage: ") and out.stderr == ""  # no node: no log line, no warning
    listed = {line.split(" (", 1)[0].strip() for line in out.stdout.splitlines() if line.startswith("  ")}
    assert {s.name for s in specs} <= listed
    for s in specs:  # each with its meaning
        assert s.doc.split(";")[0][:40] in out.stdout.replace("\n", " "), s.name
