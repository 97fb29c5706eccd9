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

from .geometry import Footprint, _field, _wrap, heading_error, points_to_map
from .modulation import _combine, _combine_weights, _det, _modulate_each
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

    Notes
    -----
    The hot path of every caller. The public helpers of this module (and of ``geometry`` and
    ``modulation``) are inlined, with the x/y components of vectors on a leading axis; what
    depends on the geometry only (Gamma, n, r, the fusion weights) is evaluated once for the
    centre and all control points. Element by element the arithmetic (and the order of every
    sum) is that of the helpers, so the result is the same to the last bit
    (tests/test_controller_regression.py).
    """
    algorithm = params.algorithm if algorithm is None else algorithm
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r} (expected one of {', '.join(ALGORITHMS)})")
    pose = agents.pose
    n = pose.shape[0]
    opose = obstacles.pose
    m = opose.shape[0]
    goals = np.asarray(goals, float).reshape(n, 3)
    visible = np.asarray(visible, bool).reshape(n, m)
    lim = params.limits
    mod = params.modulation
    vmax = lim.max_linear_speed
    # Layout: vectors have their x/y components on a leading axis, then come the points (centre
    # first, then the K control points, P = 1 + K), then the agents, then the obstacles: e.g.
    # (2, P, n, m). The centre's and the control points' parts are then contiguous (cheap to use).
    # Quantities of one value per agent are taken with the index `one`: numpy scalars for a single
    # agent (the ROS node's call; scalar arithmetic costs a tenth of that on 1-element arrays and
    # gives the same bits), (n,) arrays otherwise; the code is the same.
    one = 0 if n == 1 else slice(None)

    # Points in the map frame, (2, P, n).
    cps = agents.control_points  # (n, K, 2), NaN padding
    k = cps.shape[1]
    valid = ~np.isnan(cps[..., 0])  # (n, K)
    body = (cps if valid.all() else np.where(valid[..., None], cps, 0.0)).transpose(2, 1, 0)  # (2, K, n)
    c = np.cos(pose[:, 2])
    s = np.sin(pose[:, 2])
    centre = pose[:, :2].T[:, None, :]  # (2, 1, n)
    pts = np.empty((2, k + 1, n))
    pts[:, :1] = centre
    cb = c * body
    sb = s * body
    cp = pts[:, 1:]
    np.add(cb[0] - sb[1], centre[0], out=cp[0])
    np.add(sb[0] + cb[1], centre[1], out=cp[1])
    arm = cp - centre  # x_i - x_c, (2, K, n)

    # Sec II-B: Gamma, n, r of every obstacle at every point, (P, n, m); the normal is stored in a
    # (P, n, m, 2) buffer, the layout the safety module reads.
    he = obstacles.half_extents
    rounding = obstacles.rounding
    normal_buf = np.empty((k + 1, n, m, 2))
    gamma, _, nrm, ref = _field(pts[..., None], opose[:, :2].T[:, None, None, :], np.cos(opose[:, 2]),
                                np.sin(opose[:, 2]), he.T[:, None, None, :], rounding,
                                rounding + np.min(he, axis=-1), normal_buf.transpose(3, 0, 1, 2), (2, k + 1, n, m))
    np.copyto(gamma, np.inf, where=~visible)
    # Geometry-only factors of the modulation (Eq 4, 5, 7) and of the fusion of the obstacles.
    exponent = -np.minimum(agents.priority[:, None] / obstacles.priority[None, :], mod.priority_exponent_max)
    # eigenvalue_delta() for the control points (and below for the centre). np.power() takes fast
    # paths (1/x, x*x, sqrt x) that depend on the operands' shapes and strides, so these are exactly
    # those of modulate(): base (n, K, m) C-contiguous, exponent (n, 1, m).
    delta = np.power(np.maximum(gamma[1:].transpose(1, 0, 2), mod.gamma_floor, order="C"), exponent[:, None, :])
    delta = delta.transpose(1, 0, 2)  # (K, n, m)
    cp_lam = (np.subtract(1.0, delta, order="C"), np.add(1.0, delta, order="C"))
    det = _det(nrm, ref)
    w_obs, seen = _combine_weights(gamma, mod.weight_epsilon)
    vo = obstacles.twist[:, :2].T  # (2, m): each obstacle's linear velocity (the moving frame of Eq 2)
    # the moving frame keeps only the part of that velocity that approaches each point, along the
    # obstacle's normal there (docs/interpretation.md #5): (2, P, n, m)
    von = vo[0] * nrm[0] + vo[1] * nrm[1]
    np.maximum(von, 0.0, out=von)
    vo_eff = nrm * von
    buf = np.empty((k + 1, n, m, 2))  # the modulated velocities, one per obstacle
    buf_t = buf.transpose(3, 0, 1, 2)
    tail = mod.tail_effect

    # Eq 6 weights of the control points, (n, K) (padding has Gamma = inf, hence weight 0).
    g_pts = gamma.min(axis=-1, initial=np.inf)  # (P, n)
    gamma_cp = np.where(valid, g_pts[1:].T.copy(), np.inf)
    w = 1.0 / np.maximum(gamma_cp - 1.0, mod.weight_epsilon)
    total = w.sum(axis=-1, keepdims=True)
    some = total > 0.0
    weights = w / np.where(some, total, 1.0)
    if not some.all():  # no obstacle seen: equal weights
        weights = np.where(some, weights, valid / np.maximum(valid.sum(axis=-1, keepdims=True), 1))

    u = np.empty((k, n, 2))  # the control points' velocities
    ut = u.transpose(2, 0, 1)
    if algorithm == "hdsm":
        # Sec II-C: each control point follows its own attractor (Eq 1), modulated, fused (Eq 6).
        cg = np.cos(goals[:, 2])
        sg = np.sin(goals[:, 2])
        goal = goals[:, :2].T[:, None, :]
        np.multiply(-mod.linear_gain, cp[0] - ((cg * body[0] - sg * body[1]) + goal[0]), out=ut[0])
        np.multiply(-mod.linear_gain, cp[1] - ((sg * body[0] + cg * body[1]) + goal[1]), out=ut[1])
        u *= _speed_scale(np.hypot(ut[0], ut[1]), vmax)[..., None]
        omega0 = np.zeros(n)
    else:
        # Eq 9: initial kinematics at the centre, modulated there (Eq 2).
        tgx = goals[one, 0] - pose[one, 0]
        tgy = goals[one, 1] - pose[one, 1]
        distance = np.hypot(tgx, tgy)
        v0x = mod.linear_gain * tgx
        v0y = mod.linear_gain * tgy
        scale = _speed_scale(np.hypot(v0x, v0y), vmax)
        v0 = np.empty((n, 2))
        v0[:, 0] = v0x * scale
        v0[:, 1] = v0y * scale
        delta = np.power(np.maximum(gamma[0], mod.gamma_floor), exponent)  # base and exponent (n, m)
        _modulate_each(v0.T[..., None], vo_eff[:, 0], nrm[:, 0], ref[:, 0], det[0], 1.0 - delta,
                              1.0 + delta, tail, buf_t[:, 0])
        v0 = _combine(v0, buf[0], w_obs[0], seen[0])
        # Eq 11-12: the heading, Eq 9: the angular velocity toward it.
        omega0 = _turn_rate(pose[one, 2], goals[one, 2], v0[one, 0], v0[one, 1], agents.long_axis_yaw[one],
                            agents.symmetric[one], distance, agents.drag_factor[one], params)
        # Eq 10: rigid-body velocities of the control points.
        np.add(v0[:, 0], omega0 * -arm[1], out=ut[0])
        np.add(v0[:, 1], omega0 * arm[0], out=ut[1])
    # Each control point's velocity modulated (Eq 3), fused over the obstacles, then over the
    # points by the rigid-body fit (Eq 6).
    _modulate_each(ut[..., None], vo_eff[:, 1:], nrm[:, 1:], ref[:, 1:], det[1:], *cp_lam, tail,
                          buf_t[:, 1:])
    u = _combine(u, buf[1:], w_obs[1:], seen[1:])
    v, omega = _fit(arm, u, weights, omega0)
    vx, vy, omega = v[0, one], v[1, one], omega[one]

    min_gamma = gamma_cp.min(axis=-1) if k else np.full(n, np.inf)
    if algorithm in ("safe-hdsm", "yield-hdsm"):
        factor = _priority_factor(agents.priority, obstacles.priority, params)
        vx, vy, omega, safety_active = _safety(vx, vy, omega, distance, gamma, g_pts, normal_buf, arm, weights,
                                               one, params, factor)
        gs = params.safety.gamma_stop
        rev_gamma, rev_normal = _reverse_field(agents, obstacles, visible, gamma, normal_buf, params.safety.gamma_stop)
        if algorithm == "safe-hdsm":
            # Sec VI: the emergency stop for the agent's own control points, as printed; for a
            # neighbour's control point inside the agent's margin only the motion toward it is removed
            # (docs/interpretation.md #22)
            stop = min_gamma <= gs
            if rev_gamma.size and rev_gamma.min() <= gs:
                vx, vy, omega, rev_stop = _one_sided_stop(vx, vy, omega, n, np.full_like(gamma[1:], np.inf),
                                                          normal_buf[1:], valid, rev_gamma, rev_normal, params)
                stop = stop | rev_stop
        else:
            vx, vy, omega, stop = _one_sided_stop(vx, vy, omega, n, gamma[1:], normal_buf[1:], valid, rev_gamma,
                                                  rev_normal, params)
        if n == 1 and np.ndim(vx):  # back to the one-agent scalars
            vx, vy, omega = vx[0], vy[0], omega[0]
    else:
        safety_active = np.zeros(n, bool)
        stop = np.zeros(n, bool)

    # clip_twist()
    scale = _speed_scale(np.hypot(vx, vy), vmax)
    omega = np.minimum(np.maximum(omega, -lim.max_angular_speed), lim.max_angular_speed)
    if n == 1:
        twist = np.array([[vx * scale, vy * scale, omega]])
    else:
        twist = np.empty((n, 3))
        twist[:, 0] = vx * scale
        twist[:, 1] = vy * scale
        twist[:, 2] = omega
    if stop.any() or not np.isfinite(twist).all():
        twist[stop | ~np.isfinite(twist).all(axis=1)] = 0.0
    return Command(twist=twist, emergency_stop=stop, safety_active=safety_active, min_gamma=min_gamma)


def _speed_scale(speed, vmax):
    """The factor of :func:`clip_twist` that bounds a speed by ``vmax``: ``min(1, vmax / speed)``.

    Flooring the speed at ``vmax 2^-1000`` changes nothing (the factor is 1 below ``vmax``), and
    at ``speed = 0`` the scaled vector is 0 whatever the factor.
    """
    return np.minimum(1.0, vmax / np.maximum(speed, vmax * 2.0 ** -1000))


def _select(cond, a, b):
    """``np.where`` for arrays, a conditional expression for scalars (the one-agent path)."""
    return np.where(cond, a, b) if isinstance(cond, np.ndarray) else (a if cond else b)


def _turn_rate(yaw, goal_yaw, vx, vy, long_axis_yaw, symmetric, distance, drag_factor, params: Params):
    """omega0 = K wrap(phi_target - phi) of Eq 9, with phi_target of Eq 11-12 from the modulated v0.

    :func:`heading_error`, :func:`drag_heading`, :func:`drag_blend` inlined, on (n,) arrays or
    scalars alike.
    """
    drag = params.drag
    half_pi = np.pi / 2.0
    err = _wrap(goal_yaw - yaw)
    goal_yaw = yaw + _select(symmetric, half_pi - (half_pi - err) % np.pi, err)  # the nearer goal heading
    err = _wrap(np.arctan2(vy, vx) - long_axis_yaw - yaw)  # phi_d: long axis along the motion, the nearer way
    phi_d = _select(np.hypot(vx, vy) > drag.min_speed_for_heading, yaw + (half_pi - (half_pi - err) % np.pi), yaw)
    a1 = drag_blend(distance, drag_factor, params)
    phi_target = goal_yaw + a1 * _wrap(phi_d - goal_yaw)
    return drag.angular_gain * _wrap(phi_target - yaw)


def _fit(arm, u, weights, omega_prior):
    """:func:`rigid_body_fit` (Eq 6): ``arm`` (2, K, n), ``u`` (K, n, 2), ``weights`` (n, K).

    Returns v (2, n) and omega (n,). Up to two points the weighted sums over them (of six
    quantities at once) are written out, which gives the bits of :func:`rigid_body_fit`'s einsums;
    with more, :func:`rigid_body_fit` itself.
    """
    k, n = arm.shape[1:]
    if k > 2:
        v, omega = rigid_body_fit(np.ascontiguousarray(arm.transpose(2, 1, 0)),
                                  np.ascontiguousarray(u.transpose(1, 0, 2)), weights, omega_prior)
        return v.T, omega
    q = np.empty((6, k, n))  # J arm (2), u (2), |arm|^2, (J arm) . u
    np.negative(arm[1], out=q[0])
    q[1] = arm[0]
    q[2:4] = u.transpose(2, 0, 1)
    a2 = arm * arm
    np.add(a2[0], a2[1], out=q[4])
    ju = q[0:2] * q[2:4]
    np.add(ju[0], ju[1], out=q[5])
    sums = (weights.T * q).sum(axis=1)  # (6, n)
    c, u_mean, s, t = sums[0:2], sums[2:4], sums[4], sums[5]
    cu = c * u_mean
    cc = c * c
    eps = _FIT_REGULARISATION
    omega = (t + eps * omega_prior - (cu[0] + cu[1])) / (s - (cc[0] + cc[1]) + eps)
    return u_mean - omega * c, omega


def _priority_factor(p_self, p_other, params: Params):
    """Priority-aware safety (departure, docs/interpretation.md #23): (n, m) factors, or None if all 1.

    ``f = 1 + g log10(p_other / p_self)`` for a more important neighbour (``1 / (1 + g log10(p_self /
    p_other))`` for a less important one), clipped to ``[1 / priority_gain_max, priority_gain_max]``,
    ``g = priority_gain_per_decade``. A neighbour more important than oneself widens one's critical
    region ``Gamma_c - 1`` and strengthens the push by ``f``. Logarithmic, so that a person (10^6
    times a bed's priority in Sec VII-B: f = 4) counts more than an urgent bed (x100: f = 2).
    Equal priorities give 1: the paper's Eq 13-16 exactly.
    """
    s = params.safety
    if s.priority_gain_max == 1.0 or s.priority_gain_per_decade == 0.0 or (
            np.all(p_other == p_self[0]) and np.all(p_self == p_self[0])):
        return None
    decades = s.priority_gain_per_decade * np.log10(p_other[None, :] / p_self[:, None])
    f = np.where(decades >= 0.0, 1.0 + decades, 1.0 / (1.0 - np.minimum(decades, 0.0)))
    return np.clip(f, 1.0 / s.priority_gain_max, s.priority_gain_max)


def _reverse_field(agents: Bodies, obstacles: Bodies, visible, gamma, normal, gamma_stop: float = np.inf):
    """Gamma of each agent's own inflated footprint at its neighbours' control points.

    A virtual collision is symmetric in effect: agent i's body may sweep its margin over a
    neighbour's control point while none of i's own points is near that neighbour's margin. The
    stop therefore also watches the neighbours' control points (their footprints and control
    points are published in their descriptions).

    Returns ``gamma`` (n, m, K') (inf for unseen neighbours and padding) and the agent's outward
    normal there, (n, m, K', 2). In the swarm case (``obstacles is agents`` with symmetric
    visibility) this is the forward field transposed, at no cost.
    """
    if obstacles is agents and np.array_equal(visible, visible.T):
        g = gamma[1:].transpose(2, 1, 0)  # [i, j, k] = Gamma of i at j's k-th control point
        ok = agents.point_valid[None, :, :]
        return np.where(ok, g, np.inf), normal[1:].transpose(2, 1, 0, 3)
    ovalid = obstacles.point_valid  # (m, K')
    # conservative prefilter: a neighbour whose control points cannot come within Gamma_stop of our
    # inflated footprint (centre distance beyond its circumradius + (Gamma_stop - 1) + their reach) is
    # skipped; only Gamma <= Gamma_stop matters to the callers
    reach = np.max(np.where(ovalid, np.hypot(obstacles.control_points[..., 0], obstacles.control_points[..., 1]),
                            0.0), axis=1, initial=0.0)  # (m,)
    radius = np.hypot(agents.half_extents[:, 0], agents.half_extents[:, 1]) + agents.rounding  # (n,)
    dc = agents.pose[:, None, :2] - obstacles.pose[None, :, :2]
    near = visible & (np.hypot(dc[..., 0], dc[..., 1]) <= radius[:, None] + reach[None, :] + (gamma_stop - 1.0))
    if not near.any():
        k = obstacles.control_points.shape[1]
        return np.full((len(agents), len(obstacles), k), np.inf), np.zeros((len(agents), len(obstacles), k, 2))
    ocp = points_to_map(obstacles.pose, np.where(ovalid[..., None], obstacles.control_points, 0.0))  # (m, K', 2)
    he = agents.half_extents
    rounding = agents.rounding
    yaw = agents.pose[:, 2]
    g, _, nrm, _ = _field(ocp.transpose(2, 0, 1)[..., None], agents.pose[:, :2].T[:, None, None, :], np.cos(yaw),
                          np.sin(yaw), he.T[:, None, None, :], rounding, rounding + np.min(he, axis=-1))
    g = g.transpose(2, 0, 1)  # (n, m, K')
    g = np.where(ovalid[None] & visible[..., None], g, np.inf)
    return g, nrm.transpose(3, 1, 2, 0)


def _one_sided_stop(vx, vy, omega, n, gamma_cp, normal_cp, valid, rev_gamma, rev_normal, params: Params):
    """yield-hdsm's emergency stop: remove only the motion that takes a stop-zone pair deeper.

    Constraints ``a . v >= 0`` for every pair with Gamma <= Gamma_stop: ``a = n`` (the neighbour's
    outward normal at an own control point) or ``a = -n'`` (the own outward normal at a
    neighbour's control point). The worst violation is projected out
    ``stop_projection_iterations`` times; an agent with active constraints does not rotate; one
    whose constraints still conflict stops completely, as in safe-hdsm (docs/recommended.md).

    ``gamma_cp`` (K, n, m) and ``normal_cp`` (K, n, m, 2) at the own control points (``valid``
    (n, K)); ``rev_*`` from :func:`_reverse_field`. Returns ``vx, vy, omega`` as (n,) arrays and
    ``stop`` (n,).
    """
    gs = params.safety.gamma_stop
    own = (gamma_cp <= gs) & valid.T[:, :, None]  # (K, n, m)
    rev = rev_gamma <= gs  # (n, m, K')
    v = np.empty((n, 2))
    v[:, 0] = vx
    v[:, 1] = vy
    omega = np.broadcast_to(np.asarray(omega, float), (n,)).copy()
    if not own.any() and not rev.any():
        return v[:, 0], v[:, 1], omega, np.zeros(n, bool)
    a_own = np.where(own[..., None], normal_cp, 0.0).transpose(1, 0, 2, 3).reshape(n, -1, 2)
    a_rev = np.where(rev[..., None], -rev_normal, 0.0).reshape(n, -1, 2)
    a = np.concatenate((a_own, a_rev), axis=1)  # (n, C, 2); inactive constraints are zero rows
    rows = np.arange(n)
    for _ in range(params.urgency.stop_projection_iterations):
        av = np.einsum("nci,ni->nc", a, v)
        worst = np.argmin(av, axis=1)
        v -= np.minimum(av[rows, worst], 0.0)[:, None] * a[rows, worst]
    constrained = own.any(axis=(0, 2)) | rev.any(axis=(1, 2))
    stop = constrained & np.any(np.einsum("nci,ni->nc", a, v) < -1e-9, axis=1)
    v[stop] = 0.0
    omega[constrained] = 0.0
    return v[:, 0], v[:, 1], omega, stop


def _safety(vx, vy, omega, distance, gamma, g_pts, normal, arm, weights, one, params: Params, factor=None):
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

    ``vx, vy, omega, distance`` one value per agent (see ``one`` in :func:`compute_twists`);
    ``gamma`` (P, n, m) masked by visibility and ``g_pts`` = gamma.min(axis=-1, initial=inf); ``normal``
    (P, n, m, 2), P = 1 + K (centre first); ``arm`` (2, K, n). Returns ``vx, vy, omega`` and
    ``active`` (n,).
    """
    s = params.safety
    # critical_gamma(), Eq 13
    gamma_c = _select(distance > s.d_c, s.gamma_max, s.gamma_min + distance / s.d_c * (s.gamma_max - s.gamma_min))
    if factor is not None:
        return _safety_prioritised(vx, vy, omega, gamma_c, gamma, normal, arm, weights, one, params, factor)
    crit = gamma < np.reshape(gamma_c, (-1, 1))  # (P, n, m)
    w = np.where(crit, 1.0 / np.maximum(gamma, params.modulation.gamma_floor), 0.0)
    total = w.sum(axis=-1, keepdims=True)
    w = w / np.where(total > 0.0, total, 1.0)
    n_tot = np.einsum("pnm,pnmi->pni", w, normal)  # (P, n, 2)
    # Gamma, the smallest critical Gamma: the smallest Gamma if that is critical (g_pts: (P, n) minima)
    g_min = g_pts.min(axis=0)
    active = g_min < gamma_c
    if np.isnan(g_min).any():  # NaN input: NaN Gammas are not critical
        active = crit.any(axis=(0, 2))
        g_min = np.where(crit, gamma, np.inf).min(axis=(0, 2), initial=np.inf)
    # b = (Gamma_c - Gamma)/((Gamma_c - 1)(Gamma - 1)): 0 on entering the critical region, unbounded at contact
    act = active[one]
    gm1 = np.maximum(_select(act, g_min[one], gamma_c) - 1.0, params.modulation.weight_epsilon)
    b = _select(act, 1.0 / gm1 - 1.0 / (gamma_c - 1.0), 0.0)
    cross = arm * n_tot[1:, :, ::-1].transpose(2, 0, 1)  # arm_i x n_i, (K, n)
    cross = cross[0] - cross[1]
    if weights.shape[1] > 2:
        turn = np.einsum("nk,nk->n", weights, np.ascontiguousarray(cross.T))
    else:
        turn = (weights.T * cross).sum(axis=0)
    return vx + b * n_tot[0, one, 0], vy + b * n_tot[0, one, 1], omega + b * turn[one], active


def _safety_prioritised(vx, vy, omega, gamma_c, gamma, normal, arm, weights, one, params: Params, factor):
    """:func:`_safety` with a priority factor f_o per neighbour (n, m) (docs/interpretation.md #23).

    Each neighbour has its own critical Gamma ``1 + f_o (Gamma_c - 1)``, weight ``f_o / Gamma_o`` in
    n_tot (Eq 14) and strength ``f_o (1/(Gamma_o - 1) - 1/(Gamma_c,o - 1))``; b is the largest
    strength (Eq 15). With every f_o = 1 this is :func:`_safety` exactly.
    """
    gc = 1.0 + factor * (np.reshape(gamma_c, (-1, 1)) - 1.0)  # (n, m)
    crit = gamma < gc  # (P, n, m)
    w = np.where(crit, factor / np.maximum(gamma, params.modulation.gamma_floor), 0.0)
    total = w.sum(axis=-1, keepdims=True)
    w = w / np.where(total > 0.0, total, 1.0)
    n_tot = np.einsum("pnm,pnmi->pni", w, normal)  # (P, n, 2)
    gm1 = np.maximum(gamma - 1.0, params.modulation.weight_epsilon)
    strength = np.where(crit, factor * (1.0 / gm1 - 1.0 / (gc - 1.0)), 0.0)
    b = strength.max(axis=(0, 2), initial=0.0)  # (n,)
    active = crit.any(axis=(0, 2))
    cross = arm * n_tot[1:, :, ::-1].transpose(2, 0, 1)
    cross = cross[0] - cross[1]
    turn = (weights.T * cross).sum(axis=0) if weights.shape[1] <= 2 else np.einsum(
        "nk,nk->n", weights, np.ascontiguousarray(cross.T))
    b1 = b[one]
    return vx + b1 * n_tot[0, one, 0], vy + b1 * n_tot[0, one, 1], omega + b1 * turn[one], active
