"""The control laws ``hdsm``, ``drag-hdsm`` and ``safe-hdsm``: one implementation for every caller.

The ROS agent node (one agent, its neighbours as obstacles), the in-process simulator and
the evaluation (the whole swarm at once) all call :func:`compute_twists`. It is pure numpy,
vectorised over agents, control points and obstacles, and decides only from one frozen
snapshot of what each agent observes: its own pose and goal, and its neighbours' pose,
velocity, footprint and priority.

Frames and units: map frame, metres, radians, yaw counter-clockwise (REP 103). A twist is
``[vx, vy, omega]`` in the map frame (m/s, m/s, rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .geometry import Footprint, ObstacleField, heading_error, obstacle_field, points_to_map, wrap_angle
from .modulation import modulate, obstacle_point_velocity
from .params import ALGORITHMS, Params

__all__ = [
    "Bodies",
    "Command",
    "compute_twists",
    "critical_gamma",
    "drag_blend",
    "drag_heading",
    "rigid_body_fit",
    "control_point_weights",
    "clip_twist",
    "body_to_map_twist",
    "map_to_body_twist",
]

#: Tikhonov weight pulling omega toward its prior in the rigid-body fit (Eq 6). It only decides
#: omega where the control points cannot (one point, e.g. a circle); elsewhere it changes
#: nothing measurable, and in free space the fit stays exact.
_FIT_REGULARISATION = 1e-9


@dataclass(frozen=True)
class Bodies:
    """A frozen snapshot of agents as seen by others: pose, velocity, footprint, priority.

    Attributes
    ----------
    pose : (N, 3) [x, y, yaw], m, m, rad, map frame.
    twist : (N, 3) [vx, vy, omega], map frame (m/s, rad/s): the last velocity observed.
    half_extents : (N, 2) core-box half extents, m (zero for circles).
    body_rounding : (N,) corner radius of the true footprint, m (circle radius or 0).
    margin : (N,) margin, m.
    priority : (N,) priority gamma^s > 0 (Eq 7).
    control_points : (N, K, 2) body frame, m, NaN-padded to the largest K.
    drag_factor : (N,) mu (Eq 11). long_axis_yaw : (N,) body angle of the long axis, rad.
    symmetric : (N,) bool, pi-symmetric heading (rectangles, see ConvergenceParams).
    """

    pose: np.ndarray
    twist: np.ndarray
    half_extents: np.ndarray
    body_rounding: np.ndarray
    margin: np.ndarray
    priority: np.ndarray
    control_points: np.ndarray
    drag_factor: np.ndarray
    long_axis_yaw: np.ndarray
    symmetric: np.ndarray

    @property
    def rounding(self) -> np.ndarray:
        """(N,) corner radius of the footprint inflated by the margin, m."""
        return self.body_rounding + self.margin

    @property
    def point_valid(self) -> np.ndarray:
        """(N, K) bool: real (not padding) control points."""
        return ~np.isnan(self.control_points[..., 0])

    def __len__(self) -> int:
        return self.pose.shape[0]

    @classmethod
    def from_footprints(
        cls,
        footprints: Sequence[Footprint],
        pose,
        twist=None,
        priority=None,
        symmetric_rectangles: bool = True,
    ) -> "Bodies":
        """Build the arrays from footprints; ``twist`` defaults to zero, ``priority`` to 1."""
        n = len(footprints)
        pose = np.asarray(pose, float).reshape(n, 3)
        twist = np.zeros((n, 3)) if twist is None else np.asarray(twist, float).reshape(n, 3)
        priority = np.ones(n) if priority is None else np.asarray(priority, float).reshape(n)
        k = max((len(f.control_points) for f in footprints), default=1)
        cps = np.full((n, k, 2), np.nan)
        for i, f in enumerate(footprints):
            cps[i, : len(f.control_points)] = f.control_points_array
        return cls(
            pose=pose,
            twist=twist,
            half_extents=np.array([f.half_extents for f in footprints]).reshape(n, 2),
            body_rounding=np.array([f.body_rounding for f in footprints], float),
            margin=np.array([f.margin for f in footprints], float),
            priority=priority,
            control_points=cps,
            drag_factor=np.array([f.drag_factor for f in footprints], float),
            long_axis_yaw=np.array([f.long_axis_yaw for f in footprints], float),
            symmetric=np.array([symmetric_rectangles and f.kind == "rectangle" for f in footprints], bool),
        )

    def take(self, index) -> "Bodies":
        """The bodies at ``index`` (an int array or a boolean mask), as a new snapshot."""
        return Bodies(**{k: getattr(self, k)[index] for k in self.__dataclass_fields__})

    def replace_state(self, pose=None, twist=None) -> "Bodies":
        """The same bodies with another pose and/or twist."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        if pose is not None:
            fields["pose"] = np.asarray(pose, float)
        if twist is not None:
            fields["twist"] = np.asarray(twist, float)
        return Bodies(**fields)


@dataclass(frozen=True)
class Command:
    """The output of :func:`compute_twists` for n agents.

    Attributes
    ----------
    twist : (n, 3) [vx, vy, omega], map frame, within the speed limits, never NaN.
    emergency_stop : (n,) bool, the emergency stop fired (safe-hdsm).
    safety_active : (n,) bool, the safety module pushed (Eq 15-16).
    min_gamma : (n,) smallest Gamma of any visible obstacle at any control point (inf if none).
    """

    twist: np.ndarray
    emergency_stop: np.ndarray
    safety_active: np.ndarray
    min_gamma: np.ndarray


def clip_twist(twist, max_linear: float, max_angular: float):
    """Bound ``|v| <= max_linear`` (scaling, direction kept) and ``|omega| <= max_angular``."""
    twist = np.asarray(twist, float)
    speed = np.hypot(twist[..., 0], twist[..., 1])
    scale = np.minimum(1.0, max_linear / np.where(speed > 0.0, speed, 1.0))
    return np.stack(
        (twist[..., 0] * scale, twist[..., 1] * scale, np.clip(twist[..., 2], -max_angular, max_angular)), axis=-1
    )


def _clip_speed(v, vmax):
    speed = np.hypot(v[..., 0], v[..., 1])
    return v * np.minimum(1.0, vmax / np.where(speed > 0.0, speed, 1.0))[..., None]


def body_to_map_twist(twist_body, yaw):
    """[vx, vy, omega] in the body frame (geometry_msgs/Twist, REP 103) to the map frame."""
    t = np.asarray(twist_body, float)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack((c * t[..., 0] - s * t[..., 1], s * t[..., 0] + c * t[..., 1], t[..., 2]), axis=-1)


def map_to_body_twist(twist_map, yaw):
    """[vx, vy, omega] in the map frame to the body frame."""
    t = np.asarray(twist_map, float)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack((c * t[..., 0] + s * t[..., 1], -s * t[..., 0] + c * t[..., 1], t[..., 2]), axis=-1)


def control_point_weights(gamma_min, valid, params: Params):
    """Weights w_i of Eq 6: larger for control points closer to collision, summing to 1.

    ``w_i ~ 1 / (Gamma_i - 1)`` with Gamma_i the smallest Gamma at point i; equal weights when
    no obstacle is seen. ``gamma_min`` (n, K), ``valid`` (n, K) bool. Returns (n, K).
    """
    w = np.where(valid, 1.0 / np.maximum(gamma_min - 1.0, params.modulation.weight_epsilon), 0.0)
    total = w.sum(axis=-1, keepdims=True)
    equal = valid / np.maximum(valid.sum(axis=-1, keepdims=True), 1)
    return np.where(total > 0.0, w / np.where(total > 0.0, total, 1.0), equal)


def rigid_body_fit(arm, velocity, weights, omega_prior):
    """Rigid-body velocity (v, omega) that best explains the control-point velocities (Eq 6).

    Weighted least squares of ``v + omega J arm_i ~ u_i`` in closed form; in free space, where
    the ``u_i`` come from one rigid motion (Eq 10), it returns that motion exactly. With a
    single point, omega keeps ``omega_prior``.

    Parameters
    ----------
    arm : (n, K, 2) x_i - x_c (m). velocity : (n, K, 2) u_i (m/s). weights : (n, K), rows sum to 1.
    omega_prior : (n,) rad/s.

    Returns
    -------
    v (n, 2) m/s and omega (n,) rad/s.
    """
    jr = np.stack((-arm[..., 1], arm[..., 0]), axis=-1)
    c = np.einsum("nk,nki->ni", weights, jr)
    u_mean = np.einsum("nk,nki->ni", weights, velocity)
    s = np.einsum("nk,nk->n", weights, np.einsum("nki,nki->nk", arm, arm))
    t = np.einsum("nk,nk->n", weights, np.einsum("nki,nki->nk", jr, velocity))
    eps = _FIT_REGULARISATION
    omega = (t + eps * omega_prior - np.einsum("ni,ni->n", c, u_mean)) / (s - np.einsum("ni,ni->n", c, c) + eps)
    v = u_mean - omega[:, None] * c
    return v, omega


def critical_gamma(distance, params: Params):
    """Gamma_c(d) of Eq 13: Gamma_max beyond d_c, shrinking linearly to Gamma_min at the goal."""
    s = params.safety
    return np.where(distance > s.d_c, s.gamma_max, s.gamma_min + distance / s.d_c * (s.gamma_max - s.gamma_min))


def drag_blend(distance, drag_factor, params: Params):
    """a1 of Eq 12: 1/2 d/(d+k) (1 + tanh(mu (d - alpha))); a2 = 1 - a1."""
    p = params.drag
    return 0.5 * distance / (distance + p.k) * (1.0 + np.tanh(drag_factor * (distance - p.alpha)))


def drag_heading(yaw, velocity, long_axis_yaw, params: Params):
    """phi_d (Sec V-B): the heading aligning the long axis with the motion, the nearer of two.

    A rectangle is pi-symmetric, so of the two headings that align it the one nearer the
    current yaw is taken. Below ``min_speed_for_heading`` there is no direction of motion and
    phi_d = yaw. Returns (n,) rad.
    """
    speed = np.hypot(velocity[..., 0], velocity[..., 1])
    aligned = np.arctan2(velocity[..., 1], velocity[..., 0]) - long_axis_yaw
    # nearest of aligned and aligned + pi to the current yaw
    phi_d = yaw + heading_error(yaw, aligned, symmetric=True)
    return np.where(speed > params.drag.min_speed_for_heading, phi_d, yaw)


def compute_twists(
    agents: Bodies,
    goals,
    obstacles: Bodies,
    visible,
    params: Params,
    algorithm: str | None = None,
) -> Command:
    """Velocity commands of ``n`` agents from one snapshot (Sec II-VI).

    Parameters
    ----------
    agents : Bodies (n): the agents to command (their own pose, footprint, priority).
    goals : (n, 3) goal poses [x, y, yaw] (m, m, rad), map frame.
    obstacles : Bodies (m): everything the agents may see (the swarm, or one agent's neighbours).
    visible : (n, m) bool: obstacle j is a neighbour of agent i (False for the agent itself).
    params : Params. algorithm : ``hdsm`` | ``drag-hdsm`` | ``safe-hdsm`` (default ``params.algorithm``).

    Returns
    -------
    Command, with ``twist`` (n, 3) in the map frame, bounded by ``params.limits``.
    """
    algorithm = params.algorithm if algorithm is None else algorithm
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r} (expected one of {', '.join(ALGORITHMS)})")
    goals = np.asarray(goals, float).reshape(len(agents), 3)
    visible = np.asarray(visible, bool).reshape(len(agents), len(obstacles))
    lim = params.limits
    mod = params.modulation

    pose = agents.pose
    centre = pose[:, :2]
    valid = agents.point_valid  # (n, K)
    body_cp = np.where(valid[..., None], agents.control_points, 0.0)
    cp = points_to_map(pose, body_cp)  # (n, K, 2)
    points = np.concatenate((centre[:, None, :], cp), axis=1)  # (n, 1+K, 2): centre first

    field = obstacle_field(points, obstacles.pose[:, :2], obstacles.pose[:, 2], obstacles.half_extents,
                           obstacles.rounding)
    seen = visible[:, None, :]
    gamma = np.where(seen, field.gamma, np.inf)
    field = ObstacleField(gamma, field.normal, field.reference, field.surface)
    v_obs = obstacle_point_velocity(field, obstacles.pose[:, :2], obstacles.twist)  # (n, P, m, 2)
    ratio = (agents.priority[:, None] / obstacles.priority[None, :])[:, None, :]  # (n, 1, m)

    gamma_cp = np.where(valid, gamma[:, 1:].min(axis=-1) if gamma.shape[-1] else np.inf, np.inf)  # (n, K)
    weights = control_point_weights(gamma_cp, valid, params)
    arm = cp - centre[:, None, :]
    cp_field = ObstacleField(gamma[:, 1:], field.normal[:, 1:], field.reference[:, 1:], field.surface[:, 1:])

    if algorithm == "hdsm":
        # Sec II-C: each control point follows its own attractor (Eq 1), modulated, fused (Eq 6).
        goal_cp = points_to_map(goals, body_cp)
        u = _clip_speed(-mod.linear_gain * (cp - goal_cp), lim.max_linear_speed)
        u_mod = modulate(u, cp_field, v_obs[:, 1:], ratio, mod)
        v, omega = rigid_body_fit(arm, u_mod, weights, np.zeros(len(agents)))
    else:
        # Eq 9: initial kinematics at the centre, modulated there (Eq 2).
        to_goal = goals[:, :2] - centre
        distance = np.hypot(to_goal[:, 0], to_goal[:, 1])
        v0 = _clip_speed(mod.linear_gain * to_goal, lim.max_linear_speed)
        centre_field = ObstacleField(gamma[:, 0], field.normal[:, 0], field.reference[:, 0], field.surface[:, 0])
        v0 = modulate(v0, centre_field, v_obs[:, 0], ratio[:, 0], mod)
        # Eq 11-12: blend the drag heading and the goal heading.
        yaw = pose[:, 2]
        goal_yaw = yaw + heading_error(yaw, goals[:, 2], agents.symmetric)
        phi_d = drag_heading(yaw, v0, agents.long_axis_yaw, params)
        a1 = drag_blend(distance, agents.drag_factor, params)
        phi_target = goal_yaw + a1 * wrap_angle(phi_d - goal_yaw)
        omega0 = params.drag.angular_gain * wrap_angle(phi_target - yaw)
        # Eq 10: rigid-body velocities of the control points, each modulated (Eq 3), fused (Eq 6).
        u = v0[:, None, :] + omega0[:, None, None] * np.stack((-arm[..., 1], arm[..., 0]), axis=-1)
        u_mod = modulate(u, cp_field, v_obs[:, 1:], ratio, mod)
        v, omega = rigid_body_fit(arm, u_mod, weights, omega0)

    n = len(agents)
    safety_active = np.zeros(n, bool)
    stop = np.zeros(n, bool)
    if algorithm == "safe-hdsm":
        v, omega, safety_active = _safety(v, omega, distance, gamma, field.normal, arm, weights, params)
        stop = np.any(gamma_cp <= params.safety.gamma_stop, axis=-1)

    twist = clip_twist(np.concatenate((v, omega[:, None]), axis=1), lim.max_linear_speed, lim.max_angular_speed)
    bad = ~np.all(np.isfinite(twist), axis=1)
    twist[stop | bad] = 0.0
    return Command(twist=twist, emergency_stop=stop, safety_active=safety_active, min_gamma=gamma_cp.min(axis=-1))


def _safety(v, omega, distance, gamma, normal, arm, weights, params: Params):
    """Safety module (Eq 13-16): push away from obstacles inside the critical region.

    Eq 14: n_tot is the (1/Gamma)-weighted mean of the normals of the obstacles with
    Gamma < Gamma_c, at the centre for the linear push and at each control point (with that
    point's own critical obstacles) for the rotation. Eq 15-16 with the strength
    ``b = (Gamma_c - Gamma) / ((Gamma_c - 1)(Gamma - 1))``, Gamma the smallest critical Gamma:
    it grows without bound near contact as the text says (the printed product vanishes there)
    and, unlike the authors' ``1 / ((Gamma_c - 1)(Gamma - 1))``, starts from zero at the edge of
    the critical region, so the push has no jump that makes agents chatter
    (docs/interpretation.md). Eq 16 uses the signed cross product arm_i x n_i. The result is
    bounded by the speed limits afterwards.
    """
    gamma_c = critical_gamma(distance, params)  # (n,)
    crit = gamma < gamma_c[:, None, None]  # (n, P, m)
    w = np.where(crit, 1.0 / np.maximum(gamma, params.modulation.gamma_floor), 0.0)
    total = w.sum(axis=-1, keepdims=True)
    w = w / np.where(total > 0.0, total, 1.0)
    n_tot = np.einsum("npm,npmi->npi", w, normal)  # (n, P, 2)
    active = crit.any(axis=(1, 2))
    g_min = np.where(crit, gamma, np.inf).min(axis=(1, 2), initial=np.inf)  # m = 0: no obstacle
    # b = (Gamma_c - Gamma)/((Gamma_c - 1)(Gamma - 1)): 0 on entering the critical region, unbounded at contact
    gm1 = np.maximum(np.where(active, g_min, gamma_c) - 1.0, params.modulation.weight_epsilon)
    b = np.where(active, 1.0 / gm1 - 1.0 / (gamma_c - 1.0), 0.0)
    v = v + b[:, None] * n_tot[:, 0]
    cross = arm[..., 0] * n_tot[:, 1:, 1] - arm[..., 1] * n_tot[:, 1:, 0]  # (n, K)
    omega = omega + b * np.einsum("nk,nk->n", weights, cross)
    return v, omega, active
