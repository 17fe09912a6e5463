# The lab bench: pump and pressure sensor on real serial ports (edit the ports in
# config/params/*.yaml or here), one characterisation sweep. Same node list for
# `muaori run hardware` and `ros2 launch muaori_ros hardware.launch.py`.
name: hardware
description: real pump and sensor, one characterisation sweep
design: paper_2unit
hardware: serial
duration_s: 600
until: sweep
nodes:
  pump:
    parameter_files: [params/pump.yaml]
  pressure_sensor:
    parameter_files: [params/pressure_sensor.yaml]
  sweep:
    parameters:
      max_kpa: 45.0
      min_kpa: -40.0
      rate_ml_min: 10.0
