# Fault: the pressure sensor goes silent 60 s into the rise. The pump node's own watchdog and
# the sequencer both see the stale sensor; the pump is stopped and the fault named.
name: fault_dropout
description: "[2//3;4//6], sensor dropout during the first sweep"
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
                 sensor_dropouts: "60-600"}
  estimator: {}
  planner:
    parameters: {target_states: "11", syringe_capacity_ml: 100.0}
  sequencer: {}
