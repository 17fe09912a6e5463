# Fault: the 4 mm unit breaks at 5 kPa and never snaps. The sequencer reaches p+_4 + 2 sigma,
# waits, pushes the set-point up to 3 kPa further, then names the missing snap, stops the
# pump and returns the pressure towards zero.
name: fault_no_snap
description: "[2//3;4//6], the 4 mm unit never snaps"
design: paper_2unit
seed: 1
hardware: sim
duration_s: 1200
until: planner
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters: {mode: quasi-static, sample_period_s: 0.05, syringe_capacity_ml: 100.0,
                 syringe_fill_ml: 60.0, max_volume_ml: 55.0, min_volume_ml: -35.0,
                 fault_break_unit: 1, fault_break_pressure_kpa: 5.0}
  estimator:
    parameters:
      # the sim's tube (1 m of 1/16" ID, water): R = 6.4 kPa s/mL, what `muaori replay`
      # calibrates from a log on a real bench
      tube_resistance_kpa_per_ml_min: 0.1069
  planner:
    parameters: {target_states: "11", syringe_capacity_ml: 100.0}
  sequencer:
    parameters:
      tube_resistance_kpa_s_per_ml: 6.415
