# Section IV-F, Fig. 10: rolling by asymmetric pectoral amplitudes with a common offset.
name: rolling
title: Rolling manoeuvre with asymmetric pectoral amplitudes
figure: Fig. 10
description: >
  f = 1.9 Hz, P1 = 25 deg, P2 = 10 deg, O1 = O2 = 30 deg, tail still, from rest at 0.1 m depth.
  Fig. 10 shows the 3D trajectory and the attitude: small-scale roll together with pitch and yaw.
duration: 40
record_dt: 0.02
commands: {f: 1.9, P1: 25, P2: 10, O1: 30, O2: 30}
initial: {X: 0, Y: 0, Z: 0.1}
panels: [3d, attitude, linear, angular]
metrics: [roll_mean, roll_amp, pitch_mean, turn_rate, Vx, Vz, depth_change, t_steady]
claims:
  - text: "asymmetric amplitudes roll the fish (|mean roll| > 1 deg, the IMU accuracy)"
    metric: roll_mean
    abs_above: 1.0
  - text: "the roll stays small-scale, no continuous rotation (|mean roll| < 30 deg)"
    metric: roll_mean
    abs_below: 30.0
  - text: "the offsets pitch the fish (|mean pitch| > 1 deg)"
    metric: pitch_mean
    abs_above: 1.0
  - text: "the asymmetry also yaws it (|turn rate| > 0.5 deg/s)"
    metric: turn_rate
    abs_above: 0.5
