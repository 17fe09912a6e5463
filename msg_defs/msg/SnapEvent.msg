# One snap of one or more modules: a panel popping out on a rise or in on a fall.
# The simulator publishes true snaps; the estimator publishes detected ones.

int8 DIRECTION_OUT=1
int8 DIRECTION_IN=-1

# Stamp: time of the snap.
std_msgs/Header header
int8 direction
# Index of the module (bottom first) that snapped; -1 when not known.
int32 unit
# Group index (order of increasing panel depth); -1 when not attributed.
int32 group
# Panel depth of the group, m (NaN when not attributed).
float64 panel_depth
# Gauge pressure at the snap and either side of the step, Pa.
float64 gauge_pressure
float64 gauge_pressure_before
float64 gauge_pressure_after
# Pumped volume at the snap, m^3.
float64 pumped_volume
# 0..1; 1 for a snap known to be true (the simulator).
float64 confidence
