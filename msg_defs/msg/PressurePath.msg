# A planned pressure path: monotone sweeps from the current (state, pressure) to a goal.

std_msgs/Header header
string design
uint32 start_state
float64 start_gauge_pressure
uint32 goal_state
string goal_label
PathWaypoint[] waypoints
# Distance from the predicted tip to the target, m (NaN for a named-state goal).
float64 predicted_error
geometry_msgs/Point predicted_tip
builtin_interfaces/Duration predicted_duration
# Volume the pump must move along the path, m^3 (sum of absolute sweeps).
float64 pumped_volume
