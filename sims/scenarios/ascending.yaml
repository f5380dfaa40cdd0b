# Section IV-E, Fig. 9(a): ascending with both pectorals offset by -45 deg.
name: ascending
title: Ascending (pitching up) with the pectoral fins
figure: Fig. 9 (a)
description: >
  f = 1.5 Hz, P1 = P2 = 15 deg, O1 = O2 = -45 deg, tail still, from rest at 0.6 m depth.
  Fig. 9(a) shows the body speeds and the attitude; the paper quotes the steady speeds.
duration: 40
record_dt: 0.02
commands: {f: 1.5, P1: 15, P2: 15, O1: -45, O2: -45}
initial: {X: 0, Y: 0, Z: 0.6}
panels: [linear, attitude, xz, angular]
metrics: [Vx, Vz, climb_rate, pitch_mean, pitch_amp, roll_mean, t_steady]
claims:
  - text: steady forward speed Vx (simulated 0.122 m/s, measured 0.133 m/s)
    metric: Vx
    paper: 0.122
    measured: 0.133
    rel_tol: 0.25
  - text: steady vertical speed Vz (simulated -0.051 m/s, measured -0.045 m/s; negative = up)
    metric: Vz
    paper: -0.051
    measured: -0.045
    rel_tol: 0.25
  - text: "the pitch is positive (head raised) while ascending (> 1 deg, the IMU accuracy)"
    metric: pitch_mean
    above: 1.0
  - text: the fish rises
    metric: climb_rate
    above: 0.0
