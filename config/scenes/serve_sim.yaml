# The bench stack on simulated devices behind real pseudo-terminals. First, in another
# terminal:  muaori serve-sim paper_2unit --pump-link /tmp/muaori-pump \
#                --sensor-link /tmp/muaori-sensor --time-scale 10 --syringe-ml 60
# then `muaori run serve_sim`, or under ROS `ros2 launch muaori_ros hardware.launch.py
# scene:=serve_sim`: the same nodes and drivers as on the lab bench, through pyserial.
name: serve_sim
description: pump and pressure_sensor nodes on `muaori serve-sim` pseudo-terminals
design: paper_2unit
hardware: serial
duration_s: 60
until: sweep
nodes:
  pump:
    parameter_files: [params/pump.yaml]
    parameters:
      port: /tmp/muaori-pump
      protocol: ultra
      settle_s: 0.005
      stale_pressure_s: 1.0
  pressure_sensor:
    parameter_files: [params/pressure_sensor.yaml]
    parameters:
      port: /tmp/muaori-sensor
  sweep:
    parameters:
      max_kpa: 25.0
      min_kpa: -20.0
      rate_ml_min: 20.0
