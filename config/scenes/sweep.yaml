# Open loop: the paper's two-module actuator [2//3;4//6] on the simulator,
# swept once to +45 kPa and down to -40 kPa (past every threshold: each module snaps out
# and back in), then back to 0. Every topic goes to the bag.
name: sweep
description: paper_2unit on the simulator, one pressure sweep over all thresholds
design: paper_2unit
seed: 1
hardware: sim
duration_s: 600
until: sweep
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters:
      # The tube's time constant (~0.03 s) is short against what this scene looks at: the
      # quasi-static plant is exact enough and far cheaper (docs/numerics.md).
      mode: quasi-static
      sample_period_s: 0.05
      # The cycle moves about 40 mL in and 30 mL out: a 100 mL syringe, half full plus some.
      syringe_capacity_ml: 100.0
      syringe_fill_ml: 55.0
      max_volume_ml: 50.0
      min_volume_ml: -50.0
  sweep:
    parameters:
      max_kpa: 45.0
      min_kpa: -40.0
      rate_ml_min: 25.0
      cycles: 1
