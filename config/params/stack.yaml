# What several nodes of the stack must agree on, in one place. The ROS wildcard `/**`: every
# node given this file (`--ros-args --params-file config/params/stack.yaml`, the launch files,
# a scene's top-level `parameter_files`) takes the parameters it declares and leaves the others.
# Per node, its own parameters (a scene's node entry, `-p`) override these.
/**:
  ros__parameters:
    # The tube between the pump-side pressure sensor and the actuator: while water flows the
    # sensor reads the cavity plus R times the flow. R in kPa per mL/min (0: not known; the
    # estimator then assumes none and the sequencer measures it at each rate change).
    # 0.106917 (6.415 kPa s/mL) is 1 m of 1/16" inner diameter tube with water, the bench the
    # simulator models (an estimate); `muaori replay` fits yours from a pump log, in this unit.
    # Read by the estimator (snaps are looked for in the cavity pressure) and the sequencer
    # (it drives the cavity pressure, not the sensor's, to each set-point).
    tube_resistance_kpa_per_ml_min: 0.106917
    # Flow rate of the pump along a path (mL/min): the planner times its plans at it, the
    # sequencer drives at it.
    flow_ml_min: 10.0
    # Margin kept from each snap threshold, in threshold spreads (planner and sequencer).
    margin_sigma: 2.0
    # A new target (/muaori/target) or reach goal while a path runs: `preempt` stops the
    # running path where it is and plans the new one from the estimator's belief there (what
    # nav2 does with a new goal); `refuse` turns it away with the reason (the planner's status
    # /muaori/planner/status and a warning; a reach goal is rejected). Planner and sequencer.
    busy_policy: preempt
    # A path is a success only if, at its end, the estimator gives the planned state at least
    # this probability and its belief carried no fault during the path (sequencer).
    min_success_probability: 0.9
