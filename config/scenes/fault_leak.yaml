# Fault: the cavity leaks 4 mL/min. Pressure cannot be held: the sweep needs more volume than
# the model allows for it, the sequencer names the leak, stops and returns towards zero.
name: fault_leak
description: "[2//3;4//6], a leaking cavity"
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
                 fault_leak_ml_min: 4.0}
  estimator: {}
  planner:
    parameters: {target_states: "11", syringe_capacity_ml: 100.0}
  sequencer: {}
