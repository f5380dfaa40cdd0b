# One fin module as a component: its kinematics (eqs. 2-8) and its hydrodynamics (eqs. 9-11).
# A pectoral fin as it stands; replace `kin` by a CaudalFin for a tail (the same ports).  Used
# three times by a fish of your own (docs/blocks.md): `type: components/fin`.
name: fin
description: One fin, kinematics and hydrodynamics, with connectors drive, motion and wrench
blocks:
  kin: {type: PectoralFin, replaceable: true}
  hydro: {type: FinHydrodynamics, replaceable: true}
connections:
  hydro.fin: kin.fin                   # (r, v, n)
connectors:
  drive: kin.drive                     # in: (zeta, zeta_dot), one oscillator of a CPG
  motion: kin.motion                   # in: (V, omega), the body's motion
  wrench: hydro.wrench                 # out: (F, M), the fin's force and moment on the body
outputs:
  alpha: {from: hydro.alpha, unit: deg, description: angle of attack}
