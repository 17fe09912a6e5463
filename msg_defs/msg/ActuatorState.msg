# What the stack believes about the actuator: discrete state, belief and predicted tip.

std_msgs/Header header
# Design in the text form, bottom module first, e.g. "[2//3;4//6]".
string design
# Most probable state: its label as the paper writes it ("s^{01}") and its bits
# (bit i = group i popped out, groups in order of increasing panel depth).
string label
uint32 bits
# Probability of every state, indexed by bits; sums to 1.
float64[] belief
# Gauge pressure (Pa) and pumped volume (m^3) the belief was updated with; NaN while not
# known (before the estimator has taken its first reading against a pump status).
float64 gauge_pressure
float64 pumped_volume
# Forward model of the believed state at that pressure: tip in the base frame, m.
geometry_msgs/Point predicted_tip
# Set when the evidence contradicts every state (e.g. a snap out with every group out).
bool fault
string fault_reason
