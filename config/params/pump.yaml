# Parameters of the pump node (ROS 2 form; `ros2 run muaori_ros pump --ros-args --params-file`).
# Limits are the pump node's own, enforced whatever it is commanded. Values are our choices
# for the paper's actuators (thresholds within +-30 kPa, tens of mL of cavity): estimates.
pump:
  ros__parameters:
    port: /dev/ttyUSB0
    protocol: auto
    address: 0
    timeout_s: 1.0
    syringe_diameter_mm: 26.59
    syringe_volume_ml: 60.0
    max_pressure_kpa: 60.0
    min_pressure_kpa: -60.0
    max_volume_ml: 25.0
    min_volume_ml: -25.0
    max_rate_ml_min: 30.0
    stale_pressure_s: 0.5
    status_period_s: 0.1
