# Characterisation on the simulator: `muaori characterise DESIGN` runs this scene once per
# specimen (a seed each: the simulator's draw of that specimen's thresholds and cavity). The
# specimen is mounted dry and filled by the pump (its rest volume measured), then inflated
# past each outward snap and deflated past each inward one, `cycles` times. The command sets
# the design, the protocol's rate, cycles and margin, and the pump's limits on the
# characterise node; `--truth-library` sets the modules the sim builds.
name: characterise
description: the characterisation protocol on one simulated specimen, dry-mounted
design: "[3//1]"
seed: 1
hardware: sim
duration_s: 7200
until: characterise
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters:
      # The tube's time constant (~0.03 s) is short against the minutes of a cycle: the
      # quasi-static plant is exact enough and far cheaper (docs/numerics.md).
      mode: quasi-static
      sample_period_s: 0.05
      dry_start: true
      # A dry 40 mL module takes its rest volume and then about 20 mL more at the top of a
      # cycle: a 100 mL syringe, full.
      syringe_capacity_ml: 100.0
      syringe_fill_ml: 100.0
      max_volume_ml: 90.0
      min_volume_ml: -40.0
  estimator:
    parameters:
      # the simulator's tube (1 m of 1/16" tubing): R in kPa per mL/min
      tube_resistance_kpa_per_ml_min: 0.1069
  characterise:
    parameters:
      rate_ml_min: 10.0
      cycles: 3
      margin_kpa: 3.0
      # the pump side's own limits (`muaori characterise` copies them from it; a launch
      # file starts the node with these)
      max_volume_ml: 90.0
      min_volume_ml: -40.0
