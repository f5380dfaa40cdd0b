# Section IV-E, Fig. 9(b): descending with positive pectoral offsets, one point of the grid.
name: descending
title: Descending with the pectoral fins
figure: Fig. 9 (b)
description: >
  f = 1.5 Hz, P1 = P2 = 15 deg, O1 = O2 = 50 deg, tail still, from rest at 0.1 m depth.  Fig. 9(b)
  maps Vx and Vz over offsets 10..90 deg at 1.5 and 2.0 Hz (see the fig9b sweep).
duration: 40
record_dt: 0.02
commands: {f: 1.5, P1: 15, P2: 15, O1: 50, O2: 50}
initial: {X: 0, Y: 0, Z: 0.1}
panels: [linear, attitude, xz, angular]
metrics: [Vx, Vz, climb_rate, pitch_mean, t_steady]
claims:
  - text: positive pectoral offsets make the fish descend (Vz > 0, Z down)
    metric: Vz
    above: 0.0
  - text: it still moves forward while descending (Vx > 0)
    metric: Vx
    above: 0.0
