# Parameters of the sim node: the plant (our estimates of tubing and syringe), the sensor
# model and the same hard limits as the pump node.
sim:
  ros__parameters:
    sample_period_s: 0.01
    mode: auto
    syringe_capacity_ml: 60.0
    noise_kpa: 0.05
    sensor_output: digital
    max_pressure_kpa: 60.0
    min_pressure_kpa: -60.0
    max_volume_ml: 25.0
    min_volume_ml: -25.0
    max_rate_ml_min: 30.0
    stale_pressure_s: 0.5
