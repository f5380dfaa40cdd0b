# Section IV-D, Fig. 8: turning with a tail offset (P3 = 15 deg), one point of the grid.
name: turning
title: Turning with a deflected tail
figure: Fig. 8
description: >
  f = 1.0 Hz, P3 = 15 deg, O3 = 30 deg, from rest.  Fig. 8 maps the turning speed and radius over
  f = 0.5..1.5 Hz and O3 = 15..40 deg (see the fig8 sweep); this run shows one circle.
duration: 60
record_dt: 0.02
commands: {f: 1.0, P3: 15, O3: 30}
initial: {X: 0, Y: 0, Z: 0.1}
panels: [xy, yaw, linear, angular]
metrics: [turn_rate, turn_radius, path_speed, Vx, yaw_amp, t_steady]
claims:
  - text: "a tail offset turns the fish (|turn rate| > 0.5 deg/s, the gyro accuracy)"
    metric: turn_rate
    abs_above: 0.5
  - text: "it swims a circle of finite radius (< 5 m, the tank is 3 m x 2 m)"
    metric: turn_radius
    below: 5.0
