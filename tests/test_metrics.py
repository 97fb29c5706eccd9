"""Metrics (furniture_sim.metrics) on hand-made trajectories whose answers are known by construction."""

import math

import numpy as np
import pytest

from furniture_dsm.law import Params
from furniture_sim.metrics import compute_metrics, pair_clearance
from furniture_dsm.scenario import scenario_from_dict
from furniture_sim.simulator import Trajectory

PARAMS = Params()
DT = 0.05


def _bed(name, start, goal=None, **extra):
    d = dict(name=name, shape="rectangle", length=2.0, width=1.0, margin=0.9, start=list(start))
    d["goal"] = list(goal if goal is not None else start)
    d.update(extra)
    return d


def _traj(agents, poses):
    """Trajectory of ``agents`` (scenario dicts) through ``poses`` (T, N, 3)."""
    sc = scenario_from_dict({"agents": agents})
    poses = np.asarray(poses, float)
    return Trajectory.from_arrays(sc, np.arange(len(poses)) * DT, poses, np.zeros_like(poses))


def _polyline(points, step):
    """Poses (T, 3) along straight segments through ``points`` [(x, y)], ``step`` m apart, yaw 0."""
    out = [np.asarray(points[0], float)]
    for a, b in zip(points[:-1], points[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        k = int(round(np.linalg.norm(b - a) / step))
        out += [a + (b - a) * s for s in np.arange(1, k + 1) / k]
    xy = np.array(out)
    return np.column_stack((xy, np.zeros(len(xy))))


FAR = (50.0, 50.0, 0.0)  # a second bed far away, still at its goal


def _with_far(path):
    return np.stack((path, np.tile(FAR, (len(path), 1))), axis=1)


# Paths step 0.08 m so that no pose sits on the 0.1 m position tolerance.
STEP = 0.08


def test_straight_path_has_relative_distance_one_and_converges():
    path = _polyline([(0, 0), (4, 0)], STEP)
    m = compute_metrics(_traj([_bed("a", (0, 0, 0), (4, 0, 0)), _bed("b", FAR)], _with_far(path)), PARAMS)
    assert m.converged
    # first step within 0.1 m of the goal: x = 3.92 at step 49; the path is counted until then
    assert m.convergence_step[0] == 49
    assert m.path_length[0] == pytest.approx(3.92)
    assert m.relative_distance == pytest.approx(3.92 / 4.0)
    assert not m.virtual_collision and not m.overlap


def test_detour_ratio_and_motion_after_convergence_is_not_counted():
    # up 1.6, across 4, down 1.6 for a 4 m straight line; then a 5 cm wiggle at the goal
    path = _polyline([(0, 0), (0, 1.6), (4, 1.6), (4, 0), (4.05, 0), (4, 0)], STEP)
    m = compute_metrics(_traj([_bed("a", (0, 0, 0), (4, 0, 0)), _bed("b", FAR)], _with_far(path)), PARAMS)
    assert m.converged
    # counted until the first step within tolerance: y = 0.08 on the way down
    assert m.path_length[0] == pytest.approx(1.6 + 4.0 + 1.52)
    assert m.relative_distance == pytest.approx(7.12 / 4.0)


def test_relative_distance_is_the_mean_over_moving_agents_eq17():
    a = _polyline([(0, 0), (2, 0)], STEP)                          # 1.92 m counted for 2 m
    b = _polyline([(0, 10), (0, 11.2), (2, 11.2), (2, 10)], STEP)  # 1.2 + 2 + 1.12 m for 2 m
    t = max(len(a), len(b))
    pad = lambda p: np.vstack((p, np.repeat(p[-1:], t - len(p), 0)))  # noqa: E731
    poses = np.stack((pad(a), pad(b)), axis=1)
    m = compute_metrics(_traj([_bed("a", (0, 0, 0), (2, 0, 0)), _bed("b", (0, 10, 0), (2, 10, 0))], poses), PARAMS)
    assert m.relative_distance == pytest.approx(0.5 * (1.92 / 2 + 4.32 / 2))


def test_agent_starting_at_its_goal_is_left_out_of_eq17():
    path = _polyline([(0, 0), (3.2, 0)], STEP)
    m = compute_metrics(_traj([_bed("a", (0, 0, 0), (3.2, 0, 0)), _bed("b", FAR)], _with_far(path)), PARAMS)
    assert m.straight_distance[1] == 0.0
    assert m.relative_distance == pytest.approx(3.12 / 3.2)


def test_unconverged_run_counts_the_whole_path():
    path = _polyline([(0, 0), (2, 0)], STEP)
    m = compute_metrics(_traj([_bed("a", (0, 0, 0), (5, 0, 0)), _bed("b", FAR)], _with_far(path)), PARAMS)
    assert not m.converged and m.convergence_step[0] == -1
    assert m.relative_distance == pytest.approx(2.0 / 5.0)


@pytest.mark.parametrize("final_yaw, converged", [(0.05, True), (math.pi - 0.05, True), (0.3, False),
                                                  (math.pi / 2, False)])
def test_heading_tolerance_with_pi_symmetric_beds(final_yaw, converged):
    poses = np.array([[[0, 0, 0.0], FAR], [[0, 0, final_yaw], FAR]])
    m = compute_metrics(_traj([_bed("a", (0, 0, 0)), _bed("b", FAR)], poses), PARAMS)
    assert m.converged is converged


# Two beds side by side (yaw 0) with a gap g between their long sides: B's control points are
# 0.5 m inside B, so they are g + 0.5 from A's footprint: inside A's 0.9 m margin iff g < 0.4.
@pytest.mark.parametrize("gap, virtual, overlap", [
    (0.35, True, False),
    (0.45, False, False),
    (-0.05, True, True),
])
def test_virtual_collision_and_overlap_side_by_side(gap, virtual, overlap):
    y = 1.0 + gap
    poses = np.array([[[0, 0, 0], [0, y, 0]]] * 3, float)
    m = compute_metrics(_traj([_bed("a", (0, 0, 0)), _bed("b", (0, 5, 0))], poses), PARAMS)
    assert m.virtual_collision is virtual
    assert m.virtual_collision_steps == (3 if virtual else 0)
    assert m.overlap is overlap
    assert m.min_clearance == pytest.approx(gap)
    sd = gap + 0.5 - 0.9  # signed distance of B's control points to A's inflated footprint
    inside_scale = 0.9 + 0.5  # geometry.obstacle_field: rounding + smallest half extent
    assert m.min_gamma == pytest.approx(1.0 + sd if sd >= 0 else 1.0 + sd / inside_scale)


def test_overlap_is_from_geometry_not_gamma():
    """Zero margins: Gamma cannot see anything, the footprints still intersect (corner into side)."""
    a = dict(_bed("a", (0, 0, 0)), margin=0.0)
    b = dict(_bed("b", (0, 5, 0)), margin=0.0)
    # B turned 45 deg with a corner 5 cm into A's top side
    half_diag = math.hypot(1.0, 0.5)
    yaw = math.pi / 2 - math.atan2(0.5, 1.0)  # puts corner (-1, -0.5) of B straight below B's centre
    y = 0.5 + half_diag - 0.05
    poses = np.array([[[0, 0, 0], [0, y, yaw]]], float)
    m = compute_metrics(_traj([a, b], poses), PARAMS)
    assert m.overlap and not m.virtual_collision
    assert m.min_clearance < 0


def test_circle_clearance_and_one_step_collision():
    person = dict(name="p", shape="circle", radius=0.3, margin=0.5, start=[0, 3, 0], goal=[0, 3, 0])
    # the person 1.2 m above the bed's long side, then 0.2 m: its centre (its control point) is then
    # 0.5 m from the bed, inside the bed's 0.9 m margin; the footprints never touch
    poses = np.array([[[0, 0, 0], [0, 2.0, 0]], [[0, 0, 0], [0, 1.0, 0]], [[0, 0, 0], [0, 2.0, 0]]], float)
    traj = _traj([_bed("a", (0, 0, 0)), person], poses)
    np.testing.assert_allclose(pair_clearance(traj)[:, 0, 1], [1.2, 0.2, 1.2])
    m = compute_metrics(traj, PARAMS)
    assert m.virtual_collision and m.virtual_collision_steps == 1 and not m.overlap
    np.testing.assert_allclose(m.agent_min_clearance, [0.2, 0.2])


@pytest.mark.parametrize("start_y, goal_y, expected", [
    (3.0, 3.0, ""),          # 2 m apart: every control point outside the other's margin
    (1.3, 3.0, "start"),     # side by side 0.3 m apart: B's control points 0.8 m from A (< margin 0.9)
    (3.0, 1.3, "goal"),
    (1.3, 1.35, "start+goal"),
    (1.45, 1.45, ""),        # 0.95 m from A: just outside its margin
])
def test_inside_margin_names_where_the_scene_itself_is_a_virtual_collision(start_y, goal_y, expected):
    from furniture_sim.metrics import inside_margin
    agents = [_bed("a", (0, 0, 0), (6, 0, 0)), _bed("b", (0, start_y, 0), (6, goal_y, 0))]
    traj = _traj(agents, [[(0, 0, 0), (0, start_y, 0)]])
    assert inside_margin(traj, PARAMS) == expected


def test_a_scripted_body_counts_its_whole_path_and_never_as_converged():
    """Issue 25: a walking person (no agent) showed `(static) 0.00 m` in the ROS summary: a body nobody
    controls was "at its goal" from step 0, so its path stopped there. It has no goal: its whole path counts,
    and it stays out of every convergence count and of Eq 17."""
    from furniture_sim.simulator import simulate

    sc = scenario_from_dict({"dt": 0.05, "max_steps": 200, "agents": [
        dict(name="bed", shape="rectangle", length=2, width=1, margin=0.9, start=[0, 0, 0], goal=[3, 0, 0]),
        dict(name="nurse", shape="circle", radius=0.3, margin=0.5, start=[0, 6, 0], controlled=False,
             path=[[0, 6, 0], [4, 6, 4]])]})
    traj = simulate(sc, Params()).trajectory
    m = compute_metrics(traj, Params())
    walked = np.linalg.norm(np.diff(traj.pose[:, 1, :2], axis=0), axis=-1).sum()
    assert walked > 3.0 and m.path_length[1] == pytest.approx(walked)  # (the run ends when the bed arrives)
    assert m.relative_distance == pytest.approx(m.path_length[0] / m.straight_distance[0])
