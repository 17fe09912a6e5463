# A command to the syringe pump node. The pump node enforces its own hard limits whatever
# it is told: a command that would cross them is refused and the pump is stopped.

uint8 MODE_STOP=0
# Run at flow_rate (m^3/s): positive infuses, negative withdraws.
uint8 MODE_FLOW=1
# Clear a latched safety stop (the pump stays stopped until the next MODE_FLOW).
uint8 MODE_RESET=2
# Stop and latch a safety stop, as the pump's own limits do (an operator's stop): flow
# commands are refused until MODE_RESET.
uint8 MODE_HALT=3

std_msgs/Header header
uint8 mode
float64 flow_rate
