# The ward's static walls (polylines with a thickness and a margin): what agents must keep out of.
# The simulator (or whoever is the agents' state source) publishes them once on /ward/walls, latched
# (reliable, transient local, depth 1); agents take them only from their verified state source, so an
# agent started without the scenario still avoids the walls. An empty message: no walls.
#
# Struct of arrays, as WardState: wall k's points are (x[i], y[i]) for start[k] <= i < start[k + 1]
# (start has one entry more than there are walls, its last = len(x)); a wall is closed when its last
# point equals its first.

# stamp: when the walls were published; frame_id: map.
std_msgs/Header header

# Index of each wall's first point, then the number of points (W + 1 entries for W walls).
uint32[] start

# The points in map, m (REP 103).
float64[] x
float64[] y

# Per wall, m: the wall's full thickness (> 0) and the clearance agents' control points keep from
# its surface (>= 0).
float64[] thickness
float64[] margin
