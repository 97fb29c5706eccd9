"""furniture_sim.node.core and .config: the ROS simulator's stepping rules and parameters, without ROS."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.law import body_to_map_twist, map_to_body_twist
from furniture_dsm.errors import ConfigError
from furniture_dsm.law import load_params
from furniture_dsm.scenario import load_scenario, scenario_from_dict
from furniture_sim.node.config import SIM_PARAMETERS, sim_config
from furniture_sim.node.core import CommandLimits, SimRun, limit_command
from furniture_sim.simulator import simulate

ONE_BED = dict(dt=0.05, max_steps=50, agents=[dict(name="bed1", shape="rectangle", length=2.0, width=1.0,
                                                    margin=0.9, start=[0.0, 0.0, 0.0], goal=[4.0, 0.0, 0.0])])


def test_lockstep_fed_by_the_controller_reproduces_simulate(repo_root):
    """Commands computed from each published state and sent in the body frame: simulate()'s run."""
    scenario = load_scenario(repo_root / "config/scenarios/three_beds.yaml")
    params = load_params()
    reference = simulate(scenario, params).trajectory
    run = SimRun(scenario, params, lockstep=True)
    now = 0.0
    while run.stopped_by is None:
        run.published(now)
        stamp, pose, twist = run.state()
        assert stamp == round(run.sim.t * 1e9)
        cmd = run.sim.commands().twist  # what the agents compute from this state
        for k, name in enumerate(run.controlled):
            done = run.receive(name, map_to_body_twist(cmd[k], pose[run.index[name], 2]), now)
            assert done == (k == len(run.controlled) - 1)
        run.step(now)
        now += 0.001
    traj = run.trajectory()
    assert run.stopped_by == "converged"
    np.testing.assert_allclose(traj.pose, reference.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.twist, reference.twist, rtol=0, atol=1e-12)


def test_lockstep_refuses_to_step_early_and_counts_duplicates():
    run = SimRun(scenario_from_dict(ONE_BED), load_params(), lockstep=True)
    run.published(0.0)
    with pytest.raises(RuntimeError, match="waiting for bed1"):
        run.step(0.0)
    assert run.receive("bed1", [1.0, 0.0, 0.0], 0.01)
    assert not run.receive("bed1", [1.0, 0.0, 0.0], 0.02)
    assert run.stats["bed1"].duplicates == 1
    assert run.stats["bed1"].latency_s == [0.01]
    assert run.step(0.02) is None
    _, pose, twist = run.state()
    np.testing.assert_allclose(pose[0], [0.05, 0.0, 0.0])
    np.testing.assert_allclose(twist[0], [1.0, 0.0, 0.0])  # the twist applied during the last step


def test_realtime_uses_the_latest_command_until_it_times_out():
    run = SimRun(scenario_from_dict(ONE_BED), load_params(), lockstep=False, cmd_timeout_s=0.1)
    run.published(0.0, {"bed1": 0.0})
    run.receive("bed1", [1.0, 0.0, 0.0], 0.004)
    run.step(0.05)
    run.published(0.05)
    run.step(0.10)  # no new command, the old one is 0.096 s old: still applied, a deadline missed
    run.published(0.10)
    run.step(0.15)  # now 0.146 s old: zero
    traj = run.trajectory()
    np.testing.assert_allclose(traj.twist[:, 0, 0], [1.0, 1.0, 0.0])
    assert run.stats["bed1"].missed == 2
    assert run.stats["bed1"].latency_s == [0.004]


def test_body_frame_command_is_rotated_with_the_current_heading():
    data = yaml.safe_load(yaml.safe_dump(ONE_BED))
    data["agents"][0]["start"] = [0.0, 0.0, np.pi / 2]
    run = SimRun(scenario_from_dict(data), load_params(), lockstep=True)
    run.published(0.0)
    run.receive("bed1", [1.0, 0.0, 0.0], 0.0)
    run.step(0.0)
    np.testing.assert_allclose(run.state()[1][0], [0.0, 0.05, np.pi / 2], atol=1e-15)


def test_stop_rules_mirror_simulate():
    run = SimRun(scenario_from_dict(ONE_BED), load_params(), lockstep=True, max_steps=2)
    for _ in range(3):
        run.published(0.0)
        run.receive("bed1", [0.5, 0.0, 0.0], 0.0)
        reason = run.step(0.0)
    assert reason == "max_steps" and run.rows == 3
    still = SimRun(scenario_from_dict(ONE_BED), load_params(), lockstep=True)
    still.published(0.0)
    still.receive("bed1", [0.0, 0.0, 0.0], 0.0)
    assert still.step(0.0) == "standstill"
    still.stop("timeout")
    assert still.stopped_by == "standstill"  # the first reason sticks


def test_set_goal_counts_for_convergence():
    run = SimRun(scenario_from_dict(ONE_BED), load_params(), lockstep=True)
    run.set_goal("bed1", [0.0, 0.0, 0.0])
    run.published(0.0)
    run.receive("bed1", [0.0, 0.0, 0.0], 0.0)
    assert run.step(0.0) == "converged"
    np.testing.assert_array_equal(run.trajectory().goal, [[0.0, 0.0, 0.0]])


def test_sim_config_defaults(repo_root):
    cfg = sim_config({"scenario": str(repo_root / "config/scenarios/three_beds.yaml")})
    assert cfg.mode == "realtime" and not cfg.lockstep and cfg.max_steps == cfg.scenario.max_steps
    assert [p.name for p in SIM_PARAMETERS][:2] == ["scenario", "mode"]


@pytest.mark.parametrize("values, field", [
    ({"mode": "fast"}, "mode"),
    ({"timeout_s": -1.0}, "timeout_s"),
    ({"max_steps": 2.5}, "max_steps"),
    ({"cmd_timeout_s": 0}, "cmd_timeout_s"),
    ({"marker_every": 0}, "marker_every"),
    ({"exit_on_done": 1}, "exit_on_done"),
    ({"trajectory_file": "/tmp/x.csv"}, "trajectory_file"),
    ({"trajectory_file": "/no/such/dir/x.npz"}, "trajectory_file"),
    ({"frequency": 3}, "frequency"),
    ({"max_linear_acceleration": -2.0}, "max_linear_acceleration"),
    ({"max_angular_acceleration": float("nan")}, "max_angular_acceleration"),
    ({"max_angular_acceleration": "fast"}, "max_angular_acceleration"),
    ({"startup_timeout_s": -1.0}, "startup_timeout_s"),
    ({"stop_when_still": "no"}, "stop_when_still"),
    ({"bag": 3}, "bag"),
    ({"params_file": "/no/such/params.yaml"}, "params_file"),
])
def test_sim_config_rejects(repo_root, values, field):
    with pytest.raises(ConfigError) as err:
        sim_config({"scenario": str(repo_root / "config/scenarios/three_beds.yaml"), **values})
    assert (err.value.source, err.value.field) == ("parameter", field)


def test_sim_config_bag_must_be_new(repo_root, tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(ConfigError, match="bag: .*exists and is not an empty directory"):
        sim_config({"scenario": str(repo_root / "config/scenarios/three_beds.yaml"), "bag": str(tmp_path / "full")})


def test_sim_config_reports_the_scenario_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents: []\n")
    with pytest.raises(ConfigError, match=f"^{bad}: agents: must be a non-empty list$"):
        sim_config({"scenario": str(bad)})


# -- command policing (docs/reliability.md, docs/security.md) ---------------------------------------

LIMITS = CommandLimits(1.0, 1.0, 2.0, 2.0)


@pytest.mark.parametrize("twist, previous, expected, flags", [
    ([0.5, 0.0, 0.2], [0.5, 0.0, 0.2], [0.5, 0.0, 0.2], (False, False, False)),   # within every limit
    ([30.0, 40.0, 0.0], [0.6, 0.8, 0.0], [0.6, 0.8, 0.0], (False, True, False)),  # speed scaled, direction kept
    ([0.0, 0.0, -9.0], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0], (False, True, False)),
    ([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0], (False, False, True)),    # from rest: 2 m/s^2 x 0.05 s
    ([0.0, 0.0, 1.0], [0.0, 0.0, 0.5], [0.0, 0.0, 0.6], (False, False, True)),
    ([0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.0, 0.0], (False, False, False)),   # braking to rest: at once
    ([0.3, 0.0, 0.2], [1.0, 0.0, 1.0], [0.3, 0.0, 0.2], (False, False, False)),   # braking along the velocity
    ([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-0.1, 0.0, 0.0], (False, False, True)),  # a reversal: stop, then 2 m/s^2
    ([0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -0.1], (False, False, True)),  # likewise for omega
    ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.1, 0.0], (False, False, True)),    # a right angle at speed
    ([0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.5, 0.1, 0.0], (False, False, True)),    # brake x at once, build y at a
    ([float("nan"), 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], (True, False, False)),
    ([0.0, float("inf"), 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], (True, False, False)),
])
def test_limit_command(twist, previous, expected, flags):
    out, *got = limit_command(twist, np.asarray(previous, float), LIMITS, 0.05)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    assert tuple(got) == flags


def _distance_to_braking_segment(c, v):
    """Distance of c from the segment [0, v] (the velocities braking alone reaches)."""
    vv = float(v @ v)
    s = 0.0 if vv == 0.0 else min(max(float(c @ v) / vv, 0.0), 1.0)
    return float(np.linalg.norm(c - s * v))


finite = st.floats(-5.0, 5.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.tuples(finite, finite, finite), st.tuples(finite, finite, finite))
def test_limit_command_bounds_the_change_of_the_velocity_vector(twist, previous):
    """Any command: the applied twist is within the speed limits and within a*dt of some braking of the
    previous velocity (so |v - v_prev| <= |v_prev| + a dt, never the 2 m/s of a 1 m/s reversal), and a
    command already within both comes back unchanged."""
    limits, dt = LIMITS, 0.05
    prev = np.asarray(previous, float)
    prev[:2] *= min(1.0, 1.0 / max(np.hypot(prev[0], prev[1]), 1e-300))  # a velocity the body can have
    prev[2] = float(np.clip(prev[2], -1.0, 1.0))
    out, non_finite, _, clipped_acc = limit_command(twist, prev, limits, dt)
    assert not non_finite and np.all(np.isfinite(out))
    assert np.hypot(out[0], out[1]) <= limits.max_linear_speed + 1e-12 and abs(out[2]) <= 1.0 + 1e-12
    reach = limits.max_linear_acceleration * dt
    assert _distance_to_braking_segment(out[:2], prev[:2]) <= reach * (1 + 1e-9) + 1e-12
    assert _distance_to_braking_segment(out[2:], prev[2:]) <= limits.max_angular_acceleration * dt * (1 + 1e-9) + 1e-12
    assert np.linalg.norm(out[:2] - prev[:2]) <= np.linalg.norm(prev[:2]) + reach + 1e-9
    t = np.asarray(twist, float)
    if (not clipped_acc and np.hypot(t[0], t[1]) <= 1.0 and abs(t[2]) <= 1.0):
        assert np.array_equal(out, t)


def test_limit_command_leaves_commands_within_the_limits_bit_for_bit():
    rng = np.random.default_rng(5)
    for _ in range(200):
        t = rng.uniform(-1, 1, 3)
        t[:2] *= 0.999 / max(1.0, np.hypot(t[0], t[1]))
        out, *flags = limit_command(t, t, CommandLimits(1.0, 1.0), 0.05)
        assert not any(flags) and np.array_equal(out, t)


THREE = dict(dt=0.05, max_steps=50, agents=[
    dict(name=f"bed{i}", shape="rectangle", length=2.0, width=1.0, margin=0.9, start=[4.0 * i, 0.0, 0.0],
         goal=[4.0 * i, 8.0, 0.0]) for i in range(3)])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(finite, finite, finite), min_size=3, max_size=3),
       st.lists(st.tuples(st.floats(-3.2, 3.2), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
                min_size=3, max_size=3),
       st.lists(st.booleans(), min_size=3, max_size=3))
def test_a_steps_commands_are_each_command_rotated_and_policed(commands, states, sent):
    """The step's one compiled call for every command (SimRun._command_twists) gives what each
    command alone gives: body_to_map_twist at the body's yaw, then limit_command from the twist the
    body carries into the step; the acceleration limit counted per agent; no command, no motion."""
    run = SimRun(scenario_from_dict(THREE), load_params(), lockstep=False, cmd_timeout_s=1.0, limits=LIMITS)
    run.published(0.0)
    for i, (yaw, vx, vy, w) in enumerate(states):
        run.sim.pose[i, 2] = yaw
        run.sim.twist[i] = (vx, vy, w)
    for name, command, on in zip(run.controlled, commands, sent):
        if on:
            run.receive(name, list(command), 0.0)
    before = [run.stats[n].clipped_acceleration for n in run.controlled]
    got = run._command_twists(0.0)
    for k, name in enumerate(run.controlled):
        i = run.index[name]
        if not sent[k]:
            assert not got[k].any() and run.stats[name].clipped_acceleration == before[k]
            continue
        body = run._cmd[name][0]  # as received: speed-policed
        want, _, _, acc = limit_command(body_to_map_twist(body, run.sim.pose[i, 2]), run.sim.twist[i], LIMITS, 0.05)
        np.testing.assert_allclose(got[k], want, rtol=0, atol=1e-12)
        assert run.stats[name].clipped_acceleration == before[k] + acc


def test_sim_run_counts_what_it_clips():
    run = SimRun(scenario_from_dict(ONE_BED), load_params(), lockstep=False, cmd_timeout_s=1.0,
                 limits=LIMITS)
    run.published(0.0)
    run.receive("bed1", [5.0, 0.0, 0.0], 0.0)
    run.step(0.0)
    _, _, twist = run.state()
    np.testing.assert_allclose(twist[0], [0.1, 0.0, 0.0])  # speed clipped to 1, then ramped from rest
    run.published(0.05)
    run.receive("bed1", [float("nan"), 0.0, 0.0], 0.05)
    run.step(0.05)
    st = run.stats["bed1"]
    assert (st.commands, st.clipped_speed, st.non_finite, st.clipped_acceleration) == (2, 1, 1, 1)
    assert run.state()[2][0].tolist() == [0.0, 0.0, 0.0]
    summary = st.summary()
    assert summary["clipped_speed"] == 1 and summary["non_finite"] == 1


def test_acceleration_limits_default_to_the_mode(repo_root):
    path = str(repo_root / "config/scenarios/three_beds.yaml")
    realtime = sim_config({"scenario": path})
    assert (realtime.max_linear_acceleration, realtime.max_angular_acceleration) == (2.0, 2.0)
    lockstep = sim_config({"scenario": path, "mode": "lockstep"})
    assert (lockstep.max_linear_acceleration, lockstep.max_angular_acceleration) == (0.0, 0.0)
    pinned = sim_config({"scenario": path, "mode": "lockstep", "max_linear_acceleration": 0.5})
    assert pinned.limits == CommandLimits(1.0, 1.0, 0.5, 0.0)


def test_sim_run_limits_the_acceleration_in_the_map_frame():
    """A bed heading +y (yaw pi/2) commanded 1 m/s straight ahead (body +x) ramps up at 2 m/s^2 and
    then keeps its speed: the command, rotated to the map, is compared with the map-frame velocity it
    carries (compared in different frames it would look like a right-angle turn at every step)."""
    data = yaml.safe_load(yaml.safe_dump(ONE_BED))
    data["agents"][0]["start"] = [0.0, 0.0, np.pi / 2]
    data["agents"][0]["goal"] = [0.0, 10.0, np.pi / 2]
    run = SimRun(scenario_from_dict(data), load_params(), lockstep=False, cmd_timeout_s=1.0, limits=LIMITS)
    speeds = []
    for k in range(15):
        run.published(0.05 * k)
        run.receive("bed1", [1.0, 0.0, 0.0], 0.05 * k)
        run.step(0.05 * k)
        speeds.append(run.state()[2][0, 1])
    np.testing.assert_allclose(speeds, np.minimum(0.1 * np.arange(1, 16), 1.0), rtol=0, atol=1e-12)
    assert run.stats["bed1"].clipped_acceleration == 9


def test_lockstep_standstill_under_yield_hdsm_waits_for_the_urgency_and_restarts_with_a_new_goal():
    """Item 5 of issue 13, the ROS simulator: a bed blocked at rest (its agent answers zero) is no fixed
    point while its urgency still rises (its priority can set its neighbours moving); only at its highest
    urgency is the standstill final, at the step the in-process Simulation says so. A new goal starts its
    progress over, as the agent's does: before, the simulator's copy of the urgency stayed at its top and
    the run ended at once although the agent's priority had dropped back and would rise again."""
    from furniture_sim.simulator import Simulation

    data = yaml.safe_load(yaml.safe_dump(ONE_BED))
    data.update(law="yield-hdsm", max_steps=10_000)
    data["agents"][0]["goal"] = [10.0, 0.0, 0.0]
    scenario, params = scenario_from_dict(data), load_params()
    reference = Simulation(scenario, params)
    still = np.zeros((1, 3))
    expected = 0
    while not reference.at_fixed_point(still):
        reference.advance(still)
        expected += 1
    assert expected > 100  # stall_delay_s + ramp_s of rising urgency

    def run_still(run, steps=None):
        k = 0
        while run.stopped_by is None and (steps is None or k < steps):
            run.published(0.0)
            run.receive("bed1", [0.0, 0.0, 0.0], 0.0)
            run.step(0.0)
            k += 1
        return k

    run = SimRun(scenario, params, lockstep=True)
    assert run_still(run) == expected + 1 and run.stopped_by == "standstill"
    run = SimRun(scenario, params, lockstep=True)
    run_still(run, expected - 5)
    run.set_goal("bed1", [-10.0, 0.0, 0.0])  # the agent's urgency starts over
    assert run_still(run) == expected + 1 and run.stopped_by == "standstill"
