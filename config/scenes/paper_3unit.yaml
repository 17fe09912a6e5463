# Closed loop on the paper's three-module actuator [4\\2;3//6;4\\2] (Fig. 4): T1 ("rise above
# p+_4, fall to p-_3"), then T2 ("fall further to p-_4"), then the rowing stroke T1 -> T2 twice
# more. The targets are ours (the paper gives no coordinates): the model's tips at those two
# configurations, 2 sigma short of the snaps. The planner meets them in order along decreasing
# pressure; each cycle returns by re-opening the 3 mm panel (rise above p+_3).
name: paper_3unit
description: "[4\\2;3//6;4\\2] on the simulator: T1, T2, then the rowing cycle"
design: paper_3unit
seed: 1
hardware: sim
duration_s: 6000
until: planner
parameter_files: [params/stack.yaml]   # tube, flow, margin, busy policy: config/params/stack.yaml
nodes:
  sim:
    parameter_files: [params/sim.yaml]
    parameters:
      mode: quasi-static
      sample_period_s: 0.05
      # rising above p+_4 takes about 56 mL in, T2 about 30 mL out
      syringe_capacity_ml: 120.0
      syringe_fill_ml: 70.0
      max_volume_ml: 65.0
      min_volume_ml: -45.0
  estimator: {}
  planner:
    parameters:
      targets_mm: "-9.67, -4.42, 47.49; -11.69, -20.73, 41.61"
      order: decreasing
      cycles: 3
      syringe_capacity_ml: 120.0
  sequencer: {}
  markers: {}
