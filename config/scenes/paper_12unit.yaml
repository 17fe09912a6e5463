# Closed loop on a 12-module, three-group actuator (Delta = 2, 3, 4 mm: 8 states, 14
# transitions, like the paper's 12-unit actuator; this design is ours, the paper's is not in
# its text). Three targets, each 1 mm off a configuration of the continuum, visited in the
# quickest order. Twelve cavities in parallel need over 200 mL to rise above p+_4: the plant's
# syringe here stands for a reservoir that large (a 60 mL syringe is refused by the planner,
# try `muaori plan` on this design).
name: paper_12unit
description: "12 modules, three groups, three targets on the simulator"
design: "[2//1;2//1;2//1;3//3;3//3;3//3;4//5;4//5;4//5;3\\\\2;3\\\\2;3\\\\2]"
seed: 1
hardware: sim
duration_s: 20000
until: planner
parameter_files: [params/stack.yaml]   # tube, flow, margin, busy policy: config/params/stack.yaml
parameters:
  flow_ml_min: 30.0       # planner and sequencer
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters:
      mode: quasi-static
      sample_period_s: 0.05
      syringe_capacity_ml: 500.0
      syringe_fill_ml: 300.0
      max_volume_ml: 280.0
      min_volume_ml: -190.0
  estimator: {}
  planner:
    parameters:
      targets_mm: "-146.0, -92.0, 158.0; 11.5, 67.0, 169.0; 36.0, -59.0, 181.5"
      order: shortest
      syringe_capacity_ml: 500.0
  sequencer: {}
  markers: {}
