description: >-
  The paper's collaborative experiment: a tracker UAV finds the ball and reports its position,
  the grabber flies there and captures it; the target drone moves slowly in a straight line
  about 20 m from where our UAVs take off.
seed: 0
sim: {duration_s: 180}
wind: {mean_speed_mps: 3.0, direction_deg: 30}
target:
  pattern: {type: line, center_m: [10.0, 0.0, 8.0], heading_deg: 0.0, length_m: 16.0, speed_mps: 1.0}
uavs:
  - name: grabber
    role: grabber
    start_m: [-12.0, -4.0, 0.0]
    hold_altitude_m: 6.3
    # Own-state errors of an EKF with a standalone GNSS receiver (config/models.py, ESTIMATOR_PRESETS).
    sensors: {estimator: gnss}
    manipulator: {}
    cameras:
      - {name: grabber_body, mount: body, position_m: [0.1, 0.0, 0.2]}
      - {name: grabber_ee, mount: end_effector, pitch_up_deg: -12.0}
  - name: tracker
    role: tracker
    start_m: [-12.0, 4.0, 0.0]
    hold_altitude_m: 10.0
    sensors: {estimator: gnss}
    airframe: {mass_kg: 1.9}
    cameras:
      # Pitched down to the direction it holds the ball in (3 m below at 8 m: 20.6 deg).
      - {name: tracker_cam, mount: body, position_m: [0.2, 0.0, 0.03], pitch_up_deg: -20.0}
# Each trial draws its own situation from these ranges (DESIGN.md: trials are drawn, not
# repeated): the target anywhere in a 30 x 20 m area at 7-9.5 m, on any heading at 1-2 m/s from
# any point of its pattern, its rod swinging up to 10 deg; our UAVs taking off 12-30 m away
# facing any way; wind 0-5 m/s from any side; every camera's mount calibrated to +-0.5 deg.
# `aircatch run collaborative --seed N` replays trial N.
randomize:
  target:
    center_x_m: [-15.0, 15.0]
    center_y_m: [-10.0, 10.0]
    altitude_m: [7.0, 9.5]
    swing_deg: [0.0, 10.0]
    heading_deg: [-180.0, 180.0]
    speed_mps: [1.0, 2.0]
    phase: [0.0, 0.999]
  uav_start: {distance_m: [12.0, 30.0], yaw_deg: [-180.0, 180.0]}
  wind: {speed_mps: [0.0, 5.0], direction_deg: [-180.0, 180.0]}
  mount_error_deg: 0.5
