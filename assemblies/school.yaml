# Four prototypes side by side in one tank, each a component: its blocks are fish1.body,
# fish2.hydro3, ..., its commands fish1.f, fish2.P3, ... and its channels fish1.X, fish2.yaw, ...
# There is no hydrodynamic coupling between the fish: each feels only its own fins and body.
name: school
description: Four robofish in a row, 0.3 m apart (no hydrodynamic coupling between them)

blocks:
  fish1: {type: robofish}
  fish2: {type: robofish}
  fish3: {type: robofish}
  fish4: {type: robofish}

init:                                  # each fish's initial pose (m, deg, m/s, deg/s)
  fish1: {Y: -0.45}
  fish2: {Y: -0.15}
  fish3: {Y: 0.15}
  fish4: {Y: 0.45}
