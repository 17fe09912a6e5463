# Closed loop on the paper's two-module actuator [2//3;4//6] (Fig. 2b): the planner visits
# each of its four states in turn, each held at 0 kPa, re-planned from the estimator's belief
# before every leg; the sequencer drives the simulated pump and confirms every snap.
name: paper_2unit
description: "[2//3;4//6] on the simulator, closed loop through its four states"
design: paper_2unit
seed: 1
hardware: sim
duration_s: 4000
until: planner
parameter_files: [params/stack.yaml]   # tube, flow, margin, busy policy: config/params/stack.yaml
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters:
      # tube time constant ~0.03 s against a 0.05 s sample period: quasi-static is exact enough
      mode: quasi-static
      sample_period_s: 0.05
      # s^{11} needs 37.4 kPa, about 36 mL in: a 100 mL syringe, 60 mL in it
      syringe_capacity_ml: 100.0
      syringe_fill_ml: 60.0
      max_volume_ml: 55.0
      min_volume_ml: -35.0
  estimator: {}
  planner:
    parameters:
      target_states: "10, 01, 11, 00"
      syringe_capacity_ml: 100.0
  sequencer: {}
  markers: {}
