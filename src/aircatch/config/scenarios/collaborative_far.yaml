description: >-
  The collaborative experiment with the target out of the grabber's sight: a tracker UAV finds the ball and reports its position,
  the grabber flies there and captures it; the target drone moves slowly in a straight line,
  50 m from where our UAVs take off: too far for the grabber's camera to find it alone.
seed: 0
sim: {duration_s: 180}
wind: {mean_speed_mps: 3.0, direction_deg: 30}
target:
  pattern: {type: line, center_m: [20.0, 8.0, 8.0], heading_deg: 0.0, length_m: 16.0, speed_mps: 1.0}
uavs:
  - name: grabber
    role: grabber
    start_m: [-30.0, -12.0, 0.0]
    hold_altitude_m: 6.3
    # Own-state errors of an EKF with a standalone GNSS receiver (config/models.py, ESTIMATOR_PRESETS).
    sensors: {estimator: gnss}
    manipulator: {}
    cameras:
      - {name: grabber_body, mount: body, position_m: [0.1, 0.0, 0.2]}
      - {name: grabber_ee, mount: end_effector, pitch_up_deg: -12.0}
  - name: tracker
    role: tracker
    start_m: [-30.0, 12.0, 0.0]
    hold_altitude_m: 10.0
    sensors: {estimator: gnss}
    airframe: {mass_kg: 1.9}
    cameras:
      # Pitched down to the direction it holds the ball in (3 m below at 8 m: 20.6 deg).
      - {name: tracker_cam, mount: body, position_m: [0.2, 0.0, 0.03], pitch_up_deg: -20.0}
