# State of the syringe pump, published by the pump node (or the simulator standing in for it).

uint8 STATE_IDLE=0
uint8 STATE_INFUSING=1
uint8 STATE_WITHDRAWING=2
uint8 STATE_STALLED=3
# Stopped by the pump node's own safety logic; fault says why. Cleared by MODE_RESET.
uint8 STATE_SAFETY_STOP=4
uint8 STATE_LOST=5

std_msgs/Header header
uint8 state
# Commanded flow in m^3/s (positive infuses).
float64 flow_rate
# Net volume the syringe displaced since start, m^3 (positive = into the actuator).
float64 pumped_volume
# Volume left in the syringe, m^3 (NaN if unknown).
float64 syringe_remaining
# Why the pump stopped by itself; empty when there is no fault.
string fault
