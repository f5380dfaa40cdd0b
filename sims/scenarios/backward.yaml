# Section IV-C, Fig. 7(c,d): backward swimming by flapping the pectorals with zero offsets.
name: backward
title: Backward swimming, pectoral fins with zero offsets
figure: Fig. 7 (c, d)
description: >
  f = 1.0 Hz, P1 = P2 = 20 deg, O1 = O2 = 0, tail still.  The paper gives no time series for this
  mode, only the speed grid of Fig. 7 (c, d); the scenario shows one point of that grid.
duration: 40
record_dt: 0.02
commands: {f: 1.0, P1: 20, P2: 20}
initial: {X: 0, Y: 0, Z: 0.1}
panels: [xy, linear, attitude]
metrics: [Vx, VX_in, pitch_mean, roll_mean, turn_rate, t_steady]
claims:
  - text: flapping the pectorals with zero offsets swims backward
    metric: Vx
    below: 0.0
  - text: "a symmetric drive keeps the heading (|turn rate| < 0.5 deg/s, the gyro accuracy)"
    metric: turn_rate
    abs_below: 0.5
