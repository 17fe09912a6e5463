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
parameter_files: [params/stack.yaml]   # tube, flow, margin, busy policy: config/params/stack.yaml
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters: {mode: quasi-static, sample_period_s: 0.05, syringe_capacity_ml: 100.0,
                 syringe_fill_ml: 60.0, max_volume_ml: 55.0, min_volume_ml: -35.0,
                 fault_break_unit: 1, fault_break_pressure_kpa: 5.0}
  estimator: {}
  planner:
    parameters: {target_states: "11", syringe_capacity_ml: 100.0}
  sequencer: {}
