description: >-
  Perception test scene: the target hovers with its ball among three red decoys (a box, a second
  ball on a pole and a red roof); one UAV with a camera.
seed: 0
sim: {duration_s: 60}
wind: {mean_speed_mps: 0.0, turbulence: {enabled: false}, gusts: {enabled: false}}
target:
  pattern: {type: hover, center_m: [10.0, 0.0, 6.0]}
objects:
  - {name: red_box, kind: decoy_box, position_m: [14.0, 4.0, 0.5], size_m: [0.5, 0.5, 0.5]}
  - {name: red_pole_ball, kind: decoy_ball, position_m: [16.0, -4.0, 0.0], size_m: [0.12, 3.5, 0.1]}
  - {name: red_roof, kind: roof, position_m: [24.0, 0.0, 3.0], size_m: [4.0, 3.0, 0.15]}
uavs:
  - name: observer
    role: tracker
    start_m: [0.0, 0.0, 0.0]
    hold_altitude_m: 4.5
    # A level camera at the ball's height: the ball held at the horizon.
    tracker: {height_above_ball_m: 0.0}
    cameras:
      - {name: observer_cam, mount: body, position_m: [0.2, 0.0, 0.03]}
