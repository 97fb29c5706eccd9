"""The examples a newcomer copies (issue 24): scripts/examples/*.py run as a user would run them, their
output read for what it says, their imports held to the public API, and the runnable Examples in the
docstrings of compute_twists, Bodies and load_params run as doctests."""

from __future__ import annotations

import ast
import doctest
import importlib
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import furniture_dsm.law

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((REPO / "scripts" / "examples").glob("*.py"))
PROJECT_PACKAGES = ("furniture_dsm", "furniture_sim")
NUMBER = r"([-+]?[0-9]+(?:\.[0-9]+)?)"


def run_example(name: str, cwd: Path, *args: str) -> list[str]:
    """The lines ``python scripts/examples/<name> ARGS`` prints from ``cwd``, with this checkout's
    packages first on the path (the editable install may point to another checkout)."""
    env = dict(os.environ, TMPDIR=str(cwd / "tmp"))
    (cwd / "tmp").mkdir(exist_ok=True)
    src = [str(REPO / "src" / p) for p in PROJECT_PACKAGES]
    env["PYTHONPATH"] = os.pathsep.join([*src, *filter(None, [os.environ.get("PYTHONPATH")])])
    done = subprocess.run([sys.executable, str(REPO / "scripts" / "examples" / name), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr  # stderr may hold a first run's notices (matplotlib's font cache)
    return done.stdout.splitlines()


def parse(pattern: str, line: str) -> tuple:
    match = re.fullmatch(pattern, line)
    assert match, f"{line!r} does not match {pattern!r}"
    return match.groups()


def test_every_example_is_short_and_says_how_to_run_it():
    assert [p.name for p in EXAMPLES] == ["one_velocity.py", "read_a_bag.py", "simulate_in_code.py"]
    for path in EXAMPLES:
        assert 20 <= len(path.read_text().splitlines()) <= 60, path.name
        assert f"python scripts/examples/{path.name}" in ast.get_docstring(ast.parse(path.read_text())), path.name


def test_one_velocity_moves_the_bed_toward_its_goal_within_the_limits(tmp_path):
    alone, beside, safety = run_example("one_velocity.py", tmp_path)
    twist = (rf"vx = {NUMBER} m/s, vy = {NUMBER} m/s, omega = {NUMBER} rad/s \(map frame\), "
             rf"speed {NUMBER} m/s of at most {NUMBER} m/s")
    vx, vy, omega, speed, limit = map(float, parse(f"without the person: {twist}", alone))
    assert (vx, vy, omega, speed, limit) == (1.0, 0.0, 0.0, 1.0, 1.0)  # straight at the goal, at the limit
    vx, vy, omega, speed, limit = map(float, parse(f"beside the person: {twist}", beside))
    assert vx > 0.0 and vy < 0.0  # still toward the goal (+x), away from the person (on the left, +y)
    assert speed <= limit + 5e-4 and abs(omega) <= 1.0 + 5e-4  # params.yaml: 1 m/s, 1 rad/s
    pushed, stop, gamma = parse(rf"safety module pushed: (yes|no), emergency stop: (yes|no), smallest Gamma at "
                                rf"the bed's control points: {NUMBER} \(1: on the person's margin\)", safety)
    assert (pushed, stop) == ("yes", "no") and float(gamma) > 1.0  # a person's priority widens the push


@pytest.mark.parametrize("args", [(), ("--png",)], ids=["summary", "png"])
def test_simulate_in_code_converges_without_entering_a_margin(tmp_path, args):
    lines = run_example("simulate_in_code.py", tmp_path, *args)
    steps, seconds = parse(rf"yield-hdsm: converged yes after {NUMBER} steps \({NUMBER} s simulated\), "
                           r"ended by converged", lines[0])
    assert 0 < int(steps) < 800 and float(seconds) == pytest.approx(int(steps) * 0.05)
    clearance, relative, virtual = parse(rf"min clearance {NUMBER} m between footprints, relative distance "
                                         rf"{NUMBER} \(path / straight line, Eq 17\), virtual collisions "
                                         rf"{NUMBER} steps", lines[1])
    assert float(clearance) > 0.0 and 1.0 <= float(relative) < 2.0 and virtual == "0"
    paths = {name: (float(p), float(s)) for name, p, s in
             (parse(rf"  (\w+): path {NUMBER} m, straight {NUMBER} m", line) for line in lines[2:5])}
    assert sorted(paths) == ["bed1", "bed2", "person"]
    assert all(6.0 <= paths[b][0] < 12.0 and paths[b][1] == 6.0 for b in ("bed1", "bed2"))
    assert 0.0 < paths["person"][0] <= 8.0  # it walks 8 m in 12 s, and the run may end first
    png = tmp_path / "out" / "simulate_in_code.png"
    if args:
        assert lines[5:] == ["plot: out/simulate_in_code.png"] and png.stat().st_size > 10_000
    else:  # writes nothing unless asked
        assert len(lines) == 5 and sorted(p.name for p in tmp_path.iterdir()) == ["tmp"]


def bag_summary(lines: list[str]) -> tuple[dict, dict]:
    """``({topic: (msgtype, count)}, {body: (path_m, start_to_goal_m)})`` of read_a_bag.py's output,
    after checking its header lines."""
    k = next(i for i, line in enumerate(lines) if " messages on " in line)
    total, n_topics = parse(rf"{NUMBER} messages on {NUMBER} topics \(finalized: True\)", lines[k])
    h = next(i for i, line in enumerate(lines) if line.startswith("paths over "))
    topics = {t: (m, int(n)) for t, m, n in (parse(r"  (/\S+) +(\S+/msg/\S+) +(\d+)", x) for x in lines[k + 1:h])}
    assert len(topics) == int(n_topics) and sum(n for _, n in topics.values()) == int(total)
    parse(rf"paths over {NUMBER} s of odometry \({NUMBER} stamps\):", lines[h])
    bodies = {b: (float(p), float(s)) for b, p, s in
              (parse(rf"  (\w+): {NUMBER} m \(start to goal {NUMBER} m\)", x) for x in lines[h + 1:])}
    return topics, bodies


@pytest.fixture(scope="module")
def own_bag(tmp_path_factory):
    """``(tmp dir, output)`` of read_a_bag.py without an argument (it records a small bag itself)."""
    cwd = tmp_path_factory.mktemp("read_a_bag")
    return cwd, run_example("read_a_bag.py", cwd)


def test_read_a_bag_records_a_small_bag_reads_it_and_removes_it(own_bag):
    cwd, lines = own_bag
    (steps,) = parse(rf"recorded three_beds in-process: {NUMBER} steps", lines[0])
    topics, bodies = bag_summary(lines)
    assert topics["/scenario"] == ("std_msgs/msg/String", 1) and topics["/params"] == ("std_msgs/msg/String", 1)
    for bed in ("bed1", "bed2", "bed3"):
        assert topics[f"/{bed}/odom"] == ("nav_msgs/msg/Odometry", int(steps))
        assert topics[f"/{bed}/cmd_vel"] == ("geometry_msgs/msg/Twist", int(steps))
    assert sorted(bodies) == ["bed1", "bed2", "bed3"]
    # each bed arrives within the position tolerance (0.1 m) of its goal, on a path no shorter than that
    assert all(s - 0.1 <= p < 2.0 * s for p, s in bodies.values()), bodies
    assert sorted(p.name for p in cwd.iterdir()) == ["tmp"] and not any((cwd / "tmp").iterdir())


@pytest.mark.ros
@pytest.mark.slow
def test_read_a_bag_reads_a_bag_the_simulator_node_wrote(own_bag, ros_domain, tmp_path, three_beds):
    """sim_node's bag (as run_scenario.sh leaves it) of a lockstep run of three_beds over ROS: every
    topic is listed, and the paths are the in-process ones (lockstep reproduces the in-process run)."""
    from ros_helpers import RosHarness, start_run

    bag = tmp_path / "bag"
    with RosHarness(ros_domain) as ros:
        sim, _ = start_run(ros, three_beds, bag=bag)
        assert ros.spin_until(lambda: sim.done is not None, 90.0), sim.not_ready()
        sim.close()
    topics, bodies = bag_summary(run_example("read_a_bag.py", tmp_path, str(bag)))
    assert {"/scenario", "/params", "/tf", "/clock", "/ward/state", "/bed1/description", "/bed3/odom"} <= set(topics)
    assert bodies == bag_summary(own_bag[1])[1]


def imported_names(tree: ast.AST) -> list[tuple[str, str | None]]:
    """``(module, name)`` of every import in ``tree`` (``name`` None for ``import module``)."""
    out: list[tuple[str, str | None]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out += [(node.module or "", a.name) for a in node.names]
    return out


def private_uses(source: str) -> list[str]:
    """What ``source`` uses that is not public: a module path or name with a leading ``_``, a project
    name its module does not export in ``__all__``, or a private attribute (``x._y``)."""
    tree = ast.parse(source)
    found = []
    for module, name in imported_names(tree):
        if module == "__future__":
            continue
        if any(part.startswith("_") for part in module.split(".")) or (name or "").startswith("_"):
            found.append(f"{module}.{name}" if name else module)
        elif name and module.split(".")[0] in PROJECT_PACKAGES:
            if name not in getattr(importlib.import_module(module), "__all__", ()):
                found.append(f"{module}.{name} (not in __all__)")
    found += [f".{n.attr}" for n in ast.walk(tree) if isinstance(n, ast.Attribute)
              and n.attr.startswith("_") and not (n.attr.startswith("__") and n.attr.endswith("__"))]
    return found


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_examples_import_nothing_private(path):
    assert private_uses(path.read_text()) == []


def test_the_check_finds_private_names():
    source = ("from furniture_dsm.law.controller import _swarm\nimport furniture_sim._x\n"
              "from furniture_sim.replay import NS_PER_S\nfrom furniture_sim.simulator import simulate\nsim._visible\n")
    assert private_uses(source) == ["furniture_dsm.law.controller._swarm", "furniture_sim._x",
                                    "furniture_sim.replay.NS_PER_S (not in __all__)", "._visible"]


@pytest.mark.parametrize("name", ["compute_twists", "Bodies", "load_params"])
def test_the_docstring_examples_run(name):
    """Each Examples section runs as written (a doctest, in a namespace of its own: it imports what it uses)."""
    obj = getattr(furniture_dsm.law, name)
    tests = doctest.DocTestFinder(recurse=False).find(obj, name, globs={})
    report = io.StringIO()
    runner = doctest.DocTestRunner()
    for test in tests:
        runner.run(test, out=report.write)
    assert runner.tries >= 3 and runner.failures == 0, report.getvalue()
