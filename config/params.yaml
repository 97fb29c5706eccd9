# Parameters of the control law (furniture_dsm.params.Params). Values of the paper, Sec VII, and of
# the team's reading notes on it (kept with the paper, outside this repository; docs/interpretation.md
# says where each value comes from). Every field is validated on load; units in brackets.
law: safe-hdsm            # hdsm | drag-hdsm | safe-hdsm | yield-hdsm (recommended)
modulation:                     # Eq 2-5, 7
  linear_gain: 1.0              # [1/s] f(x) = -k (x - x_a) (Eq 1, 9)
  gamma_floor: 0.001            # [-] smallest Gamma in (1/Gamma)^p inside an obstacle (bounds the repulsion)
  weight_epsilon: 1.0e-06       # [-] floor of (Gamma - 1) in closeness weights
  priority_exponent_max: 50.0   # [-] cap on p_self / p_other in Eq 7
  tail_effect: false            # keep modulating a velocity that already leaves the obstacle
drag:                           # Eq 9-12
  angular_gain: 3.0             # [1/s] K in omega = K (phi_target - phi)
  alpha: 1.5                    # [m] goal distance where turning to the goal heading takes over
  k: 0.01                       # [m] d / (d + k) makes a1 vanish at the goal
  min_speed_for_heading: 0.001  # [m/s] below it the motion has no direction: phi_d = phi
safety:                         # Eq 13-16, Sec VII
  gamma_stop: 1.1               # [-] emergency stop at a control point with Gamma <= this
  gamma_min: 1.2                # [-] critical Gamma at the goal (> gamma_stop)
  gamma_max: 2.0                # [-] critical Gamma far from the goal (> gamma_min)
  d_c: 1.0                      # [m] goal distance below which Gamma_c shrinks linearly
  priority_gain_max: 4.0        # [-] a higher-priority neighbour widens Gamma_c - 1 and the push by up to this (1: the paper)
  priority_gain_per_decade: 0.5 # [-] factor = 1 + this * log10(p_other / p_self), clipped to [1/max, max]
  stop_approach_rate: 10.0      # [1/s] a pair approaches the stop zone no faster than this x (Gamma - gamma_stop)
  wall_factor: 0.5              # [-] a wall's factor in the safety module: critical Gamma 1 + this (Gamma_c - 1) (issue 26)
urgency:                        # yield-hdsm only: a stalled agent raises its published priority
  progress_speed: 0.1           # [m/s] coming closer to the goal more slowly than this on average counts as stalled
  stall_delay_s: 4.0            # [s] time without progress before the priority rises
  ramp_s: 3.0                   # [s] time over which it rises to the maximum
  max_priority_factor: 100.0    # [-] largest multiple of the base priority
  stop_projection_iterations: 4 # [-] passes removing the approaching velocity in the one-sided stop
inputs:                         # what the law accepts as a neighbour's state; beyond it the agent stops
  max_abs_position: 10000.0     # [m]
  max_abs_yaw: 10000.0          # [rad]
  max_linear_speed: 50.0        # [m/s]
  max_angular_speed: 50.0       # [rad/s]
  max_size: 100.0               # [m] footprint extent, margin, control-point arm
  priority_range: 1.0e+09       # [-] priority within [1/this, this]
limits:
  max_linear_speed: 1.0         # [m/s]
  max_angular_speed: 1.0        # [rad/s]
convergence:
  position_tolerance: 0.1       # [m]
  yaw_tolerance: 0.1            # [rad]
  symmetric_rectangle_heading: true  # a rectangle may arrive at goal yaw or goal yaw + pi
perception:                     # not in the paper (docs/interpretation.md #36)
  range_m: 0.0                  # [m] neighbours whose centre is farther are left out of the law; 0: unlimited (the paper)
routing:                        # not in the paper (docs/interpretation.md #43): walls only
  enabled: true                 # head for a route's next point when the goal is behind a wall
  clearance_m: 0.2              # [m] the roadmap's nodes lie this far beyond a wall's margin
  directions: 8                 # [-] roadmap nodes around each end of a wall segment
