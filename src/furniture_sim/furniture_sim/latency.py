"""Late agents without ROS: the realtime simulator with answers that arrive late (docs/latency.md).

An overloaded machine makes every agent answer late and seldom: on 2 cores with 25 agents per
process, each answered one state in 4-5, a quarter of a second or more after it was published,
and beds collided. :func:`delayed_run` reproduces that in one process and deterministically, with
the agents' real decision code (:func:`furniture_dsm.agent.decision.decide` with the node's
:class:`~furniture_dsm.agent.neighbours.PeerTable`, :class:`~furniture_dsm.agent.latency.CommandHistory`
and :class:`~furniture_dsm.agent.progress.UrgencyTracker`) and the ROS simulator's logic
(:class:`~furniture_sim.node.core.SimRun`, realtime, its command timeout and acceleration limits):

- state k is published at wall time ``k dt``; agent ``i`` answers it only if
  ``(k - phase_i) % answer_every == 0`` (phases drawn from ``seed``), from every body's state k;
- its command is sent ``delay_steps * dt`` later (just before that step is taken) and applied
  from step ``k + delay_steps`` until the agent's next command or the timeout.

So the age of the state an agent decides from is ``delay_steps * dt``, the measured latency the
node compensates (``latency_compensation``). Pure: no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from furniture_dsm.agent.config import agent_config
from furniture_dsm.agent.decision import decide, latency_compensated, own_bodies
from furniture_dsm.agent.latency import CommandHistory
from furniture_dsm.agent.neighbours import PeerTable
from furniture_dsm.agent.progress import UrgencyTracker
from furniture_dsm.law import Params

from .metrics import pair_clearance
from .node.config import DEFAULT_ANGULAR_ACCELERATION, DEFAULT_LINEAR_ACCELERATION
from .node.core import CommandLimits, SimRun
from .run_support import agent_parameters
from furniture_dsm.scenario import Scenario
from .simulator import Trajectory

__all__ = ["LatencyRun", "delayed_run"]

NS_PER_S = 1_000_000_000
#: The command goes out this long before the step it is applied at (s): it arrives in time.
_SEND_AHEAD_S = 1e-4


@dataclass(frozen=True)
class LatencyRun:
    """Outcome of :func:`delayed_run`: the trajectory, why it ended, the smallest clearance
    between true footprints (m), the number of pairs that overlapped, and how many decisions
    compensated their latency."""

    trajectory: Trajectory
    stopped_by: str
    steps: int
    min_clearance: float
    overlapping_pairs: int
    decisions: int
    compensated: int

    @property
    def converged(self) -> bool:
        return self.stopped_by == "converged"


def delayed_run(scenario: Scenario, params: Params, *, delay_steps: int, answer_every: int = 1,
                compensate: bool = True, seed: int = 0, cmd_timeout_s: float = 0.25,
                max_steps: Optional[int] = None) -> LatencyRun:
    """Run ``scenario`` in realtime with every agent answering late (see the module docstring).

    Parameters
    ----------
    delay_steps : >= 0, how many steps after a state's publication its answer is applied.
    answer_every : >= 1, each agent answers one state in this many.
    compensate : the agents' ``latency_compensation`` parameter.
    cmd_timeout_s : the simulator's. max_steps : None: the scenario's.
    """
    if delay_steps < 0 or answer_every < 1:
        raise ValueError(f"delay_steps >= 0 and answer_every >= 1, got {delay_steps} and {answer_every}")
    dt = scenario.dt
    limits = CommandLimits(params.limits.max_linear_speed, params.limits.max_angular_speed,
                           DEFAULT_LINEAR_ACCELERATION, DEFAULT_ANGULAR_ACCELERATION)
    run = SimRun(scenario, params, lockstep=False, cmd_timeout_s=cmd_timeout_s, max_steps=max_steps, limits=limits)
    names = run.names
    footprints = [a.footprint for a in scenario.agents]
    agents = {}
    for values in agent_parameters(scenario, lockstep=False).values():
        p = dict(values["ros__parameters"], latency_compensation=bool(compensate))
        cfg = agent_config(p, params)
        table = PeerTable(params.convergence.symmetric_rectangle_heading, stale_after_s=cfg.stale_after_s,
                          stale_speed_m_s=params.limits.max_linear_speed, stale_margin_max_m=cfg.stale_margin_max_m)
        urgency = UrgencyTracker(cfg.priority, params, params.convergence.symmetric_rectangle_heading, cfg.urgency)
        agents[cfg.name] = (cfg, table, CommandHistory(cfg.max_latency_s + cfg.period_s), urgency)
    published = {n: float(a.priority) for n, a in zip(names, scenario.agents)}
    phase = np.random.default_rng(seed).integers(0, answer_every, len(names))
    pending: list[tuple[int, str, np.ndarray]] = []
    decisions = compensated = 0
    delay_s = delay_steps * dt
    while True:
        k = run.step_index
        now_s = k * dt
        run.published(now_s)
        stamp, pose, twist = run.state()
        for i, name in enumerate(names):
            if name not in agents or (k - phase[i]) % answer_every:
                continue
            cfg, table, sent, urgency = agents[name]
            for j, other in enumerate(names):
                if j != i:
                    table.describe(other, footprints[j], published[other])
                    table.observe(other, stamp, pose[j], twist[j])
            sent_ns = int(round((now_s + max(delay_s - _SEND_AHEAD_S, 0.0)) * NS_PER_S))
            horizon = (sent_ns - int(round(now_s * NS_PER_S))) / NS_PER_S
            priority = urgency.priority
            predicted = None
            if latency_compensated(cfg, stamp, horizon):
                compensated += 1
                predicted = sent.predict(pose[i], int(round(now_s * NS_PER_S)), sent_ns, 1.0, cfg.max_latency_s)
            decision = decide(cfg, pose[i], run.goals[i], table, own_bodies(cfg, pose[i], priority), stamp, horizon,
                              predicted)
            decisions += 1
            published[name] = priority
            urgency.update(stamp, pose[i], run.goals[i])
            sent.sent(sent_ns, decision.twist_body)
            pending.append((k + delay_steps, name, decision.twist_body))
        due = [c for c in pending if c[0] <= k]
        pending = [c for c in pending if c[0] > k]
        for _, name, twist_body in due:
            run.receive(name, twist_body, now_s)
        stopped = run.step(now_s + _SEND_AHEAD_S)
        if stopped is not None:
            break
    traj = run.trajectory()
    clearance = pair_clearance(traj)
    overlapping = int(np.triu((clearance < 0.0).any(axis=0), 1).sum())
    return LatencyRun(trajectory=traj, stopped_by=stopped, steps=run.step_index, min_clearance=float(clearance.min()),
                      overlapping_pairs=overlapping, decisions=decisions, compensated=compensated)
