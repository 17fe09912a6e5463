# The hardware stack on the simulator's serial twins: the real Harvard pump driver and ASDX
# bridge reader talk bytes to simulated devices sharing one plant, on the wall clock
# (the plant runs twin_time_scale times faster). Checks the pump and sensor nodes end to end.
name: twins
description: pump and pressure_sensor nodes on the serial twins, one sweep of the 2 mm group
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
      protocol: ultra
      timeout_s: 0.25
      settle_s: 0.005
      # Pump I/O blocks the in-process graph for tens of ms per poll: leave the watchdog
      # room for it (on the twin 1 s of wall time is 10 s of plant time).
      stale_pressure_s: 1.0
  pressure_sensor:
    parameter_files: [params/pressure_sensor.yaml]
  sweep:
    # The twins' plant has the default 60 mL syringe, half full: sweep the Delta = 2 mm
    # group only (p+ 17.5, p- -14 kPa), which needs well under 30 mL either way.
    parameters:
      max_kpa: 22.0
      min_kpa: -18.0
      rate_ml_min: 20.0
