# Parameters of the pressure_sensor node (ASDXRRX015PDAA5 behind the lab's ADC bridge).
pressure_sensor:
  ros__parameters:
    port: /dev/ttyACM0
    baudrate: 115200
    calibration_file: ""
    calibrate_zero: false
    sample_period_s: 0.01
    stale_after_s: 0.1
    window: 16
    publish_absolute: false
    ambient_kpa: 101.325
