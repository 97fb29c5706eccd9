"""furniture-field: the law's field around one agent, from a scenario's start or a bag, and its picture.

The arrays the picture is drawn from are checked against the law called directly at sample points
(Gamma, the ``point`` and ``agent`` fields), the point field for impenetrability (Eq 8), the bag path
against the in-process simulator's own commands, and every bad argument for one line and status 2.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from io_faults import full_disk, listing
from rclpy.serialization import serialize_message

from furniture_dsm.law import (Bodies, Circle, Rectangle, compute_twists, load_params, map_to_body_twist,
                               params_from_dict, params_to_dict)
from furniture_dsm.law.kinematics import attractor_velocity
from furniture_dsm.law.modulation import modulate_point
from furniture_dsm.ros import convert as rc
from furniture_dsm.scenario import load_scenario, resolve_scenario
from furniture_sim.bag import BagWriter
from furniture_sim.field import (FieldScene, agent_command, agent_field, compute_field, main, point_field,
                                 published_priorities, scene_at_start, scene_from_trajectory)
from furniture_sim.field_plot import DPI, FIGSIZE_IN
from furniture_sim.node.recorder import Recorder
from furniture_sim.replay import bag_messages, load_bag_trajectory
from furniture_sim.simulator import Simulation

NS = 1_000_000_000
#: Grid cells sampled in the comparisons with the law: (row, column) of a 21 x 21 grid.
SAMPLES = [(0, 0), (3, 17), (10, 10), (12, 4), (17, 9), (20, 20)]
#: Steps of the recorded in-process run of the assistive room (urgency raises chair2's priority at 113).
RECORDED_STEPS = 150
#: Impenetrability is checked at boundary points at least this far (m) from another neighbour's inflated
#: footprint, to this tolerance (m/s): the fusion leaks (1e-6 / 0.01)^2 of a neighbour 1 cm away.
ALONE_M = 0.01
INWARD_TOLERANCE = 1e-6


@pytest.fixture(scope="module")
def params():
    return load_params(None)


@pytest.fixture(scope="module")
def three_beds(repo_root, params):
    return scene_at_start(load_scenario(repo_root / "config/scenarios/three_beds.yaml"), params, "bed1")


def _gamma_of(scene: FieldScene, j: int, point) -> float:
    """Gamma of body j's inflated footprint at ``point``, through its Shape (not the field module's call)."""
    return float(scene.footprints[j].gamma(np.asarray(point, float), scene.snapshot.pose[j]))


def _law_point_velocity(scene: FieldScene, point) -> np.ndarray:
    """The modulated velocity of a point at ``point`` (Eq 1-7), composed here from the law's kernels and the
    neighbours' Shapes."""
    nb = scene.neighbours
    fields = [scene.footprints[j].field(np.asarray(point, float), scene.snapshot.pose[j]) for j in nb]
    gamma = np.array([float(f.gamma) for f in fields])
    normal = np.array([f.normal for f in fields]).reshape(len(nb), 2)
    reference = np.array([f.reference for f in fields]).reshape(len(nb), 2)
    prm = scene.params
    v0 = attractor_velocity(point[0], point[1], scene.goal[0], scene.goal[1], prm.modulation.linear_gain,
                            prm.limits.max_linear_speed)
    prio = scene.snapshot.priority
    return np.array(modulate_point(v0[0], v0[1], gamma, normal, reference,
                                   np.ascontiguousarray(scene.snapshot.twist[nb, :2]), prio[scene.agent] / prio[nb],
                                   len(nb), prm.modulation.gamma_floor, prm.modulation.priority_exponent_max,
                                   prm.modulation.weight_epsilon, prm.modulation.tail_effect))


# -- (a), (b): the arrays are the law's ------------------------------------------------------------------


def test_gamma_levels_are_the_footprints_gamma(three_beds):
    arrays = compute_field(three_beds, "point", n=21)
    assert arrays.gamma.shape == (21, 21, 2) and arrays.velocity.shape == (21, 21, 2)
    for r, c in SAMPLES:
        point = arrays.points[r, c]
        assert tuple(point) == (arrays.xs[c], arrays.ys[r])
        for q, j in enumerate(three_beds.neighbours):
            assert arrays.gamma[r, c, q] == pytest.approx(_gamma_of(three_beds, j, point), abs=1e-12)


def test_point_field_is_the_law_at_sample_points(three_beds):
    arrays = compute_field(three_beds, "point", n=21)
    for r, c in SAMPLES:
        np.testing.assert_allclose(arrays.velocity[r, c], _law_point_velocity(three_beds, arrays.points[r, c]),
                                   rtol=0, atol=1e-12)


def test_agent_field_is_compute_twists_at_sample_points(three_beds):
    arrays = compute_field(three_beds, "agent", n=21)
    scene = three_beds
    me = scene.footprints[scene.agent]
    nb = scene.neighbours
    others = Bodies.from_shapes([scene.footprints[j] for j in nb], scene.snapshot.pose[nb], scene.snapshot.twist[nb],
                                scene.snapshot.priority[nb])
    for r, c in SAMPLES:
        x, y = arrays.points[r, c]
        agent = Bodies.from_shapes([me], [[x, y, scene.snapshot.pose[scene.agent, 2]]],
                                   priority=[scene.snapshot.priority[scene.agent]])
        cmd = compute_twists(agent, scene.goal[None], others, np.ones((1, len(nb)), bool), scene.params,
                             scene.law)
        np.testing.assert_allclose(arrays.velocity[r, c], cmd.twist[0, :2], rtol=0, atol=1e-12)


def test_the_command_is_the_simulators_first(repo_root, params, three_beds):
    sim = Simulation(load_scenario(repo_root / "config/scenarios/three_beds.yaml"), params)
    np.testing.assert_array_equal(agent_command(three_beds).twist[0], sim.full_twist(sim.commands())[0])
    np.testing.assert_allclose(agent_field(three_beds, three_beds.snapshot.pose[0, :2]), sim.commands().twist[0, :2],
                               rtol=0, atol=1e-12)


def _circle_scene(params, moving) -> FieldScene:
    """A person-sized circle agent under hdsm (its one control point at its centre) and a bed moving at it."""
    fast = params_from_dict({**params_to_dict(params), "limits": {"max_linear_speed": 10.0, "max_angular_speed": 1.0}})
    shapes = (Circle(0.3, 0.5), Rectangle(2.0, 1.0, 0.9))
    snapshot = Bodies.from_shapes(shapes, [[0.0, 0.0, 0.0], [2.5, 0.8, 0.4]], [[0, 0, 0], [*moving, 0.0]], [1.0, 3.0])
    return FieldScene(snapshot, shapes, ("me", "bed"), 0, np.array([5.0, 0.0, 0.0]), np.array([False, True]), fast,
                      "hdsm", 0.0, "test")


@pytest.mark.parametrize("moving", [(0.0, 0.0), (-0.4, -0.2)])
def test_point_field_is_the_command_of_a_one_point_agent(params, moving):
    """Under hdsm an agent whose only control point is its centre is commanded the point field itself (within
    the speed limit): the point field is what the law does to a control point, moving frame included."""
    scene = _circle_scene(params, moving)
    xs, ys = np.meshgrid(np.linspace(-1.0, 4.0, 9), np.linspace(-2.0, 3.0, 9))
    points = np.stack((xs, ys), -1)
    outside = (scene.footprints[1].gamma(points, scene.snapshot.pose[1]) > 1.0)
    both = point_field(scene, points), agent_field(scene, points)
    np.testing.assert_allclose(both[0][outside], both[1][outside], rtol=0, atol=1e-12)


# -- impenetrability (Eq 8) -------------------------------------------------------------------------------


def _boundary_points(scene: FieldScene, j: int) -> np.ndarray:
    """Points on neighbour j's Gamma = 1 set: the vertices of its inflated outline."""
    return scene.footprints[j].outline(scene.snapshot.pose[j], inflated=True, n_arc=12)


@pytest.mark.parametrize("which", ["start", "bag"])
def test_the_point_field_never_points_into_a_neighbour(three_beds, recorded_read, params, which):
    scene = three_beds if which == "start" else _bag_scene_at(recorded_read, params, "bed", 40)
    assert which == "start" or np.abs(scene.snapshot.twist[scene.neighbours, :2]).max() > 0.1  # moving neighbours
    checked = 0
    for j in scene.neighbours:
        points = _boundary_points(scene, j)
        f = scene.footprints[j].field(points, scene.snapshot.pose[j])
        np.testing.assert_allclose(f.gamma, 1.0, atol=1e-12)
        # where another neighbour's inflated footprint overlaps this boundary, two obstacles are at contact
        # and Eq 8 promises nothing: those points are left out, and so are those within ALONE_M of another
        # neighbour (the fusion weighs it (weight_epsilon / (Gamma - 1))^2 as much as the one at contact)
        alone = np.ones(len(points), bool)
        for k in scene.neighbours:
            if k != j:
                alone &= scene.footprints[k].gamma(points, scene.snapshot.pose[k]) > 1.0 + ALONE_M
        inward = -np.einsum("pk,pk->p", point_field(scene, points[alone]), f.normal[alone])
        assert inward.size == 0 or inward.max() <= INWARD_TOLERANCE, (scene.names[j], inward.max())
        checked += inward.size
    assert checked > 50


# -- (d) the bag path: an in-process run recorded as sim_node records it ------------------------------------


@pytest.fixture(scope="module")
def recorded(repo_root, params, tmp_path_factory):
    """``(bag, commands)``: the assistive room (yield-hdsm, a scripted person) run in-process for
    RECORDED_STEPS steps and recorded with sim_node's Recorder: odometry (carrying the twist applied over the
    step before), commands, descriptions whenever a published priority changes. ``commands`` (K, N, 3):
    the simulator's twists of every step."""
    scenario = load_scenario(repo_root / "config/scenarios/assistive_room.yaml")
    bag = tmp_path_factory.mktemp("field") / "bag"
    sim = Simulation(scenario, params)
    recorder = Recorder(bag, scenario, params)
    dt_ns = round(scenario.dt * NS)
    published: dict = {}
    raised = set()
    commands = []
    for k in range(RECORDED_STEPS + 1):
        stamp, snapshot = k * dt_ns, sim.snapshot()
        twist = sim.full_twist(sim.commands())
        for j, a in enumerate(scenario.agents):
            if published.get(a.name) != snapshot.priority[j]:
                published[a.name] = snapshot.priority[j]
                if snapshot.priority[j] != a.priority:
                    raised.add(a.name)
                recorder.record(f"/{a.name}/description",
                                serialize_message(rc.description_msg(a.name, a.footprint, snapshot.priority[j])), stamp)
            recorder.record(f"/{a.name}/odom", serialize_message(rc.odometry_msg(a.name, stamp, sim.pose[j],
                                                                                 sim.twist[j])), stamp)
            if a.controlled:
                body = map_to_body_twist(twist[j], sim.pose[j, 2])
                recorder.record(f"/{a.name}/cmd_vel", serialize_message(rc.twist_msg(body)), stamp)
        commands.append(twist)
        sim.advance(twist)
    recorder.close()
    assert raised, "urgency raised no priority within the run"
    return bag, np.array(commands)


@pytest.fixture(scope="module")
def recorded_read(recorded):
    """``(trajectory, messages)`` of the recorded bag, read once (the replay's readers)."""
    bag, _ = recorded
    return load_bag_trajectory(bag)[0], bag_messages(bag)


def _bag_scene_at(recorded_read, params, agent, k):
    traj, messages = recorded_read
    prio = published_priorities(messages, list(traj.names), k * traj.dt, traj.priority)
    return scene_from_trajectory(traj, params, agent, k * traj.dt, "yield-hdsm", prio)


@pytest.mark.parametrize("k", [0, 40, 130, RECORDED_STEPS])
def test_a_bag_scene_gives_the_recorded_command(recorded, recorded_read, params, k):
    """At every recorded instant the scene rebuilt from the bag (poses, the velocities each agent saw,
    the published priorities) gives each agent the very command the simulator computed then."""
    _, commands = recorded
    traj = recorded_read[0]
    for i in np.flatnonzero(traj.controlled):
        scene = _bag_scene_at(recorded_read, params, str(traj.names[i]), k)
        assert scene.t_s == pytest.approx(k * traj.dt, abs=1e-9)
        np.testing.assert_allclose(agent_command(scene).twist[0], commands[k, i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(scene.recorded_twist, commands[k, i], rtol=0, atol=1e-9)


@pytest.mark.ros
@pytest.mark.slow
def test_a_lockstep_bag_over_ros_gives_every_recorded_command(repo_root, ros_domain, tmp_path):
    """A bag written by sim_node in a lockstep run of three_beds (the simulator and three agents over ROS): at
    every recorded instant the scene read back gives each agent the twist the run applied (to 1e-12), so the
    in-process bag above follows sim_node's conventions."""
    from ros_helpers import RosHarness, start_run

    from furniture_sim.replay import params_from_bag

    bag = tmp_path / "bag"
    with RosHarness(ros_domain) as ros:
        sim, _ = start_run(ros, repo_root / "config/scenarios/three_beds.yaml", bag=bag)
        assert ros.spin_until(lambda: sim.done is not None, 90.0), sim.not_ready()
        sim.close()
    traj, report = load_bag_trajectory(bag)
    params = params_from_bag(bag)
    assert report.finalized and len(traj.t) > 100
    for k in range(len(traj.t)):
        for name in traj.names:
            scene = scene_from_trajectory(traj, params, str(name), traj.t[k], "safe-hdsm")
            np.testing.assert_allclose(agent_command(scene).twist[0], scene.recorded_twist, rtol=0, atol=1e-12)


def test_published_priorities_are_the_last_at_or_before_the_time(tmp_path):
    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        w.add_topic("/a/description", "furniture_msgs/msg/AgentDescription", latched=True)
        for t_s, prio in ((0.0, 1.0), (1.0, 5.0), (2.0, 7.0)):
            w.write("/a/description", round(t_s * NS), serialize_message(rc.description_msg("a", Circle(0.3, 0.5),
                                                                                             prio)))
    messages = bag_messages(bag)
    assert [published_priorities(messages, ["a", "b"], t, [9.0, 2.0]).tolist() for t in (0.5, 1.0, 5.0)] == [
        [1.0, 2.0], [5.0, 2.0], [7.0, 2.0]]


# -- (c) the picture ----------------------------------------------------------------------------------------


def _png_size(path) -> tuple:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and data.endswith(b"IEND\xaeB`\x82")
    return struct.unpack(">II", data[16:24])


@pytest.mark.parametrize("extra", [[], ["--field", "agent", "--grid", "30", "--extent", "-2", "8", "-4", "4"]])
def test_the_png_is_written(tmp_path, capsys, extra):
    png = tmp_path / "field.png"
    assert main(["three_beds", "--agent", "bed1", "--png", str(png), *extra]) == 0
    out, err = capsys.readouterr()
    assert err == "" and out.startswith(f"{png}: bed1 at t = 0.00 s (start), safe-hdsm: v = (")
    assert _png_size(png) == (round(FIGSIZE_IN[0] * DPI), round(FIGSIZE_IN[1] * DPI))
    assert listing(tmp_path) == ["field.png"]  # no temporary file left


def test_the_png_of_a_bag_instant(recorded, repo_root, tmp_path, capsys):
    bag, _ = recorded
    png = tmp_path / "bag.png"
    assert main([str(repo_root / "config/scenarios/assistive_room.yaml"), "--agent", "chair2", "--bag", str(bag),
                 "--time", "6.5", "--png", str(png)]) == 0
    assert capsys.readouterr().out.startswith(f"{png}: chair2 at t = 6.50 s (bag), yield-hdsm:")
    assert _png_size(png) == (round(FIGSIZE_IN[0] * DPI), round(FIGSIZE_IN[1] * DPI))


def test_a_failed_write_is_one_line_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", lambda self, path, **kw: full_disk(path))
    png = tmp_path / "field.png"
    assert main(["three_beds", "--agent", "bed1", "--png", str(png)]) == 2
    assert capsys.readouterr().err.splitlines() == [f"error: --png: {png}: cannot write (No space left on device)"]
    assert listing(tmp_path) == []


# -- (e) bad arguments: one line, status 2, nothing written ------------------------------------------------


@pytest.fixture
def workdir(tmp_path, monkeypatch, recorded):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.yaml").write_text("agents:\n  - {name: a, shape: rectangle, length: -1, width: 1, margin: 0.5, "
                                       "start: [0, 0, 0]}\n")
    (tmp_path / "dir.png").mkdir()
    (tmp_path / "empty_bag").mkdir()
    return tmp_path


BAD = [
    (["--agent", "nobody"], "error: --agent: 'nobody' is not a body of {three} (its bodies: bed1, bed2, bed3)"),
    (["--agent", "chair"], "error: --agent: 'chair' is not controlled in {fig6}: no law commands it (controlled: "
                           "bed)"),
    (["--time", "1"], "error: --time: needs --bag (without a bag the scene is the scenario's start)"),
    (["--bag", "{bag}"], "error: --bag: needs --time T (s): the instant of the run to draw"),
    (["--bag", "{bag}", "--time", "99"], "error: --time: 99 s is outside the bag's run (0.000 .. 7.500 s)"),
    (["--bag", "{bag}", "--time", "-1"], "error: --time: -1 s is outside the bag's run (0.000 .. 7.500 s)"),
    (["--bag", "{bag}", "--time", "nan"], "error: --time: must be a finite number of seconds, got nan"),
    (["--bag", "{bag}", "--time", "1", "--agent", "bed1"], "error: --bag: {bag}: its bodies (bed, table1, "),
    (["--bag", "/no/such/bag", "--time", "1"], "error: --bag: /no/such/bag: no such bag"),
    (["--bag", "empty_bag", "--time", "1"], "error: no .mcap file in bag directory"),
    (["--png", "/proc/x.png"], "error: --png: /proc/x.png: cannot create a file in /proc"),
    (["--png", "x.jpg"], "error: --png: x.jpg: must end in .png"),
    (["--png", "dir.png"], "error: --png: dir.png: is a directory"),
    (["--png", "nowhere/x.png"], "error: --png: nowhere/x.png: directory nowhere does not exist"),
    (["--grid", "3"], "error: --grid: must be in 10..400, got 3"),
    (["--grid", "many"], "error: argument --grid: invalid int value: 'many'"),
    (["--extent", "1", "0", "0", "1"], "error: --extent: must be finite with XMIN < XMAX and YMIN < YMAX, got 1 0 0 1"),
    (["--extent", "0", "1"], "error: argument --extent: expected 4 arguments"),
    (["--field", "gamma"], "error: argument --field: invalid choice: 'gamma'"),
    (["--law", "orca"], "error: --law: unknown law 'orca'"),
    (["--params", "missing.yaml"], "error: missing.yaml: cannot read file (No such file or directory)"),
    (["--bogus"], "error: unrecognized arguments: --bogus"),
]


def _argv(case: list, bag) -> list:
    """The bad case completed with what it does not replace: scenario (three_beds, or the bag's with --bag),
    --agent and --png."""
    scenario = "assistive_room" if "--bag" in case and "--agent" not in case else "three_beds"
    if case[:2] == ["--agent", "chair"]:
        scenario = "fig6_equal"
    argv = [scenario] + [a.format(bag=bag) for a in case]
    if "--agent" not in case:
        argv += ["--agent", "bed" if scenario == "assistive_room" else "bed1"]
    if "--png" not in case:
        argv += ["--png", "out.png"]
    return argv


@pytest.mark.parametrize("case, message", BAD, ids=[" ".join(c) for c, _ in BAD])
def test_bad_arguments_exit_2_with_one_line(workdir, recorded, capsys, case, message):
    bag, _ = recorded
    before = listing(workdir)
    assert main(_argv(case, bag)) == 2
    out, err = capsys.readouterr()
    expected = message.format(bag=bag, three=resolve_scenario("three_beds"), fig6=resolve_scenario("fig6_equal"))
    assert len(err.splitlines()) == 1 and err.endswith("\n") and out == "", err
    assert err.startswith(expected), err
    assert "Traceback" not in err
    assert listing(workdir) == before


@pytest.mark.parametrize("scenario, message", [
    ("bad.yaml", "error: bad.yaml: agents[0].length: must be > 0, got -1"),
    ("nosuch", "error: SCENARIO: 'nosuch': no such file, and no scenario of that name (known: "),
    ("/no/such.yaml", "error: /no/such.yaml: cannot read file (No such file or directory)"),
])
def test_a_bad_scenario_is_one_line(workdir, capsys, scenario, message):
    assert main([scenario, "--agent", "a", "--png", "out.png"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith(message), err


def test_a_missing_required_argument_is_one_line(capsys):
    assert main(["three_beds", "--agent", "bed1"]) == 2
    assert capsys.readouterr().err.splitlines() == ["error: the following arguments are required: --png"]


def test_help_exits_0(capsys):
    assert main(["--help"]) == 0
    assert "--field" in capsys.readouterr().out
