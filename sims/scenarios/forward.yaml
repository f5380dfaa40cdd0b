# Section IV-C, Fig. 6: tail-driven forward swimming from rest.
name: forward
title: Forward swimming, tail only
figure: Fig. 6
description: >
  f = 1.0 Hz, P3 = 15 deg, pectorals still, from rest.  Fig. 6 shows the trajectory, the yaw angle,
  and the body-frame linear and angular speeds, with their axial and lateral oscillations.
duration: 40
record_dt: 0.02
commands: {f: 1.0, P3: 15}
initial: {X: 0, Y: 0, Z: 0.1}
panels: [xy, yaw, linear, angular]
metrics: [Vx, Vx_amp, VX_in, VY_in, lateral_amp, yaw_amp, turn_rate, t_steady]
claims:
  - text: the tail alone drives the fish forward
    metric: Vx
    above: 0.0
  - text: "yaw oscillates with the tail beat (lateral oscillation, Fig. 6b); measurable: > 2 deg IMU accuracy"
    metric: yaw_amp
    above: 2.0
  - text: "the surge speed oscillates with the beat (Fig. 6c)"
    metric: Vx_amp
    above: 0.0
