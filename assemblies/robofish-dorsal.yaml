# A fourth fin: a dorsal fin on the back (5 cm above the C.M., 4 cm aft), flapping about the body's
# vertical axis like the caudal fin, with its own (fourth) CPG oscillator and commands P4, O4.
name: robofish-dorsal
extends: robofish.yaml
description: Prototype plus an actuated dorsal fin (four fins)

blocks:
  cpg:
    structure: {n: 4}
    params: {kappa: [3 1/s, 3 1/s, 3 1/s, 3 1/s], nu: [3 1/s, 3 1/s, 3 1/s, 3 1/s],
             mu: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], phi: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]}
  fin4:
    type: CaudalFin
    params: {a: 0.04 m, b: 0.0 m, c: -0.05 m, r_c: 0.04 m}
  hydro4:
    type: FinHydrodynamics
    params: {rho: 1000 kg/m^3, S: 0.003 m^2, c_L1: 0.8, c_L2: -0.2, c_D0: 0.1, c_D1: 0.0, c_D2: 2.5}

connections:
  fin4.drive: cpg.drive[3]
  fin4.motion: body.motion
  hydro4.fin: fin4.fin
  body.wrench: [hydro1.wrench, hydro2.wrench, hydro3.wrench, hydro4.wrench, hull.wrench, weight.wrench]

inputs:
  P4: {to: "cpg.P[3]", unit: deg, start: 0, min: -90, max: 90, description: dorsal amplitude}
  O4: {to: "cpg.O[3]", unit: deg, start: 0, min: -90, max: 90, description: dorsal offset}

outputs:
  zeta4: {from: "cpg.zeta[3]", unit: deg, description: dorsal fin angle}
