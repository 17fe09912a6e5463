# One monotone sweep of a pressure path: reach this set-point and expect this state after it.

# Gauge pressure set-point, Pa.
float64 gauge_pressure
uint32 expected_state
string expected_label
