# The demo: the paper's two-module actuator [2//3;4//6] on the simulator, closed loop. The
# planner sends the tip to a point (met on the continuum: s^{10} under a light vacuum), then
# to the state s^{01}; the estimator follows the snaps, the sequencer drives the pump and
# confirms each one. Every topic goes to the bag. (The open-loop sweep is scene `sweep`.)
name: demo
description: paper_2unit on the simulator, closed loop to a point and a state
design: paper_2unit
seed: 1
hardware: sim
duration_s: 2000
until: planner
parameter_files: [params/stack.yaml]   # tube, flow, margin, busy policy: config/params/stack.yaml
parameters:
  flow_ml_min: 20.0       # planner and sequencer
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters:
      # The tube's time constant (~0.03 s) is short against what this scene looks at: the
      # quasi-static plant is exact enough and far cheaper (docs/numerics.md).
      mode: quasi-static
      sample_period_s: 0.05
      # s^{01} is reached through s^{11} at 37.4 kPa, about 36 mL in
      syringe_capacity_ml: 100.0
      syringe_fill_ml: 60.0
      max_volume_ml: 55.0
      min_volume_ml: -35.0
  estimator: {}
  planner:
    parameters:
      targets_mm: "3.48, -6.1, 43.19"
      target_states: "01"
      syringe_capacity_ml: 100.0
  sequencer: {}
  markers: {}
