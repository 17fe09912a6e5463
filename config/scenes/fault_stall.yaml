# Fault: the pump stalls (occlusion) 10 mL into the rise towards s^{11}. The sequencer names
# the pump fault and stops; the tour ends; the bag holds everything up to the stop.
name: fault_stall
description: "[2//3;4//6], pump stalls during the first sweep"
design: paper_2unit
seed: 1
hardware: sim
duration_s: 600
until: planner
parameter_files: [params/stack.yaml]   # tube, flow, margin, busy policy: config/params/stack.yaml
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters: {mode: quasi-static, sample_period_s: 0.05, syringe_capacity_ml: 100.0,
                 syringe_fill_ml: 60.0, max_volume_ml: 55.0, min_volume_ml: -35.0,
                 fault_stall_at_ml: 10.0}
  estimator: {}
  planner:
    parameters: {target_states: "11", syringe_capacity_ml: 100.0}
  sequencer: {}
