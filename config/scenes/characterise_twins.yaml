# Characterisation on the serial twins: the real Harvard pump driver and ASDX bridge reader
# talk bytes to simulated devices on one plant, on the wall clock (the plant runs
# twin_time_scale times faster), with the estimator and the characterise protocol as on the
# rig. `muaori characterise DESIGN --scene characterise_twins` runs it once per specimen;
# the twins' plant (`twin:`, the sim node's parameters) gets the command's truth library, a
# seed per specimen and a dry mount. With `twin:` the graph runs on the plant's time: every
# period and limit below is in plant seconds (10 of them a wall second).
name: characterise_twins
description: the characterisation protocol through the real drivers on the serial twins
design: "[3//1]"
seed: 1
hardware: twins
# 2x the wall, not the twins scene's 10x: the drivers' serial exchanges take tens of ms of
# wall time, so a pump start or stop is stamped that much times the scale off its step in
# the pressure, and the tube's R fitted from those steps (which the thresholds are corrected
# with) comes out low; on a loaded 2-core machine R was 18 % low at 2x (0.4 kPa on the
# thresholds at 20 mL/min), 24 % at 5x, and at 10x the log was unusable.
twin_time_scale: 2.0
duration_s: 1800
until: characterise
twin:
  # a dry 40 mL module, then the cycle's 20 mL more: a 100 mL syringe, full
  syringe_capacity_ml: 100.0
  syringe_fill_ml: 100.0
  # the digital ASDX (14 bits, 0.016 kPa a count) behind the bridge: a 10-bit analog bridge
  # (0.25 kPa a count) gave six times the estimator's false events on the same run
  sensor_output: digital
nodes:
  pump:
    parameter_files: [params/pump.yaml]
    parameters:
      protocol: ultra
      timeout_s: 0.25
      settle_s: 0.005
      # a poll's serial exchange takes tens of ms of wall time: one poll a wall tenth of a
      # second, and room for the I/O blocking the in-process graph (1 s of wall time)
      status_period_s: 1.0
      stale_pressure_s: 10.0
      syringe_volume_ml: 100.0
      max_volume_ml: 90.0
      min_volume_ml: -40.0
  pressure_sensor:
    parameter_files: [params/pressure_sensor.yaml]
    parameters:
      # the bridge twin's 100 lines a wall second
      sample_period_s: 0.1
  estimator:
    parameters:
      tube_resistance_kpa_per_ml_min: 0.1069
  characterise:
    parameters:
      rate_ml_min: 10.0
      cycles: 3
      margin_kpa: 3.0
      # the pump side's own limits (`muaori characterise` copies them from it; a launch
      # file starts the node with these)
      max_volume_ml: 90.0
      min_volume_ml: -40.0
