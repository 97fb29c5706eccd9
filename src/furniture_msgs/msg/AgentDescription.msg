# One agent (a piece of furniture) as its neighbours need it: footprint, margin, control points,
# priority and control law. Published latched (reliable, transient local, depth 1) on
# /<name>/description by the agent, or by the simulator for a body nobody controls.

# The version of the furniture_dsm wire protocol this message belongs to. A receiver drops a
# description whose protocol_version differs from its own PROTOCOL_VERSION. Version 2 added
# cmd_vel_publisher_gid.
uint16 PROTOCOL_VERSION=2

# frame_id: the agent's body frame <name>/base_link (REP 103: x along the footprint's length,
# y left); stamp: when it was published (simulated time under a simulator).
std_msgs/Header header

# PROTOCOL_VERSION of the sender.
uint16 protocol_version

# Footprint kind, one of furniture_dsm.law.SHAPES (e.g. "rectangle", "circle").
string shape

# The kind's size parameters by name (like sensor_msgs/JointState), m: a rectangle gives
# ["length", "width"], a circle ["radius"].
string[] dimension_names
float64[] dimensions

# Clearance other agents' control points keep from the footprint, m (Gamma = 1 on the footprint
# inflated by it).
float64 margin

# Control points in header.frame_id, m (z = 0): the points this agent steers clear of others with.
geometry_msgs/Point[] control_points

# Effective priority gamma^s of Eq 7, > 0 (yield-hdsm raises it while the agent makes no progress).
float64 priority

# The control law the agent runs (a name of furniture_dsm.law.LAWS, e.g. "yield-hdsm"). The field keeps
# the old spelling of "law" so that clients and recorded bags of this interface stay valid.
string algorithm

# The GID of the publisher this agent sends its /<name>/cmd_vel commands with (rmw_gid_t data, 16
# bytes under ROS 2 Jazzy); empty for a body nobody controls. The simulator obeys /<name>/cmd_vel
# only from this publisher (and operators it was told to accept).
uint8[] cmd_vel_publisher_gid
