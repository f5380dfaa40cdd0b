# Section IV-G, Fig. 11: spiral = descending with the pectorals plus a deflected tail.
name: spiral
title: 3D spiral from the surface
figure: Fig. 11
description: >
  f = 1.1 Hz, P1 = P2 = 10 deg, O1 = O2 = 8 deg, P3 = 0, O3 = 35 deg, from rest at the surface.
  In the experiment the robot spirals down and nears the bottom of the 0.9 m deep pool after 60 s.
duration: 60
record_dt: 0.02
commands: {f: 1.1, P1: 10, P2: 10, O1: 8, O2: 8, O3: 35}
initial: {X: 0, Y: 0, Z: 0.0}
panels: [3d, xz, xy, attitude]
metrics: [depth_change, climb_rate, turn_rate, turn_radius, path_speed, Vx, t_steady]
claims:
  - text: "it spirals down and nears the pool bottom (0.9 m) after 60 s"
    metric: depth_change
    paper: 0.9
    rel_tol: 0.5
  - text: "it turns while descending (|turn rate| > 0.5 deg/s)"
    metric: turn_rate
    abs_above: 0.5
