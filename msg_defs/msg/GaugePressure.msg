# Gauge pressure (relative to the ambient) at the pressure sensor, in Pa.
# sensor_msgs/FluidPressure is documented as absolute pressure; our sensor measures gauge
# pressure, so it travels in this message of our own (see the pressure_sensor node, which can
# also publish FluidPressure with a configured ambient added).

uint8 STATUS_VALID=0
uint8 STATUS_SATURATED_HIGH=1
uint8 STATUS_SATURATED_LOW=2
uint8 STATUS_STALE=3
uint8 STATUS_FAULT=4

std_msgs/Header header
# Pa above ambient; NaN whenever status is not STATUS_VALID.
float64 gauge_pressure
# Pa^2; 0 means unknown.
float64 variance
uint8 status
