# The state of every body of a ward at one tick: what the ward's localisation knows. The simulator
# stands in for it; on real robots furniture_dsm's ward_relay gathers it from every /<name>/odom.
# Published on /ward/state, one message per tick (reliable, volatile, depth 10), by the agents' state
# source only (their state_source parameter): a message of any other publisher is ignored.
#
# Struct of arrays: every array holds one entry per body, in the order of names, so that a receiver
# reads the whole ward vectorised (a float64[] arrives as one buffer) instead of one message per body.

# stamp: the tick's time (simulated time under the simulator); frame_id: map.
std_msgs/Header header

# The tick: the simulator's step index, or the relay's count of the messages it sent.
uint64 tick

# The bodies' names (their topics are /<name>/...).
string[] names

# Each body's own stamp, ns: the time its pose was measured (the simulator's: header.stamp for all;
# the relay's: each body's latest odometry).
int64[] stamps_ns

# Pose in map, REP 103: m, m, rad (yaw counter-clockwise).
float64[] x
float64[] y
float64[] yaw

# Twist in map (not in the body frame as in nav_msgs/Odometry: what neighbours' avoidance uses):
# m/s, m/s, rad/s.
float64[] vx
float64[] vy
float64[] omega
