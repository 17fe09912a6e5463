# The hardware stack on the simulator's serial twins: the real Harvard pump driver and ASDX
# bridge reader talk bytes to simulated devices sharing one plant, on the wall clock
# (the plant runs twin_time_scale times faster). Checks the pump and sensor nodes end to end.
name: twins
description: pump and pressure_sensor nodes on the serial twins, one sweep
design: paper_2unit
seed: 1
hardware: twins
twin_time_scale: 10.0
duration_s: 40
until: sweep
nodes:
  pump:
    parameter_files: [params/pump.yaml]
    parameters:
      protocol: elite
      timeout_s: 0.25
      # On the twin 1 s of wall time is 10 s of plant time: scale the watchdog with it.
      stale_pressure_s: 0.2
  pressure_sensor:
    parameter_files: [params/pressure_sensor.yaml]
  sweep:
    parameters:
      max_kpa: 45.0
      min_kpa: -40.0
      rate_ml_min: 2.0
