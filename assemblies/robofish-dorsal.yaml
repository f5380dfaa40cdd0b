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
  sum:
    structure: {terms: [fin1, fin2, fin3, fin4, hull, weight]}

connections:
  fin4.zeta: cpg.zeta[3]
  fin4.zeta_dot: cpg.zeta_dot[3]
  fin4.V: body.V
  fin4.omega: body.omega
  hydro4.r: fin4.r
  hydro4.v: fin4.v
  hydro4.n: fin4.n
  sum.F_fin4: hydro4.F
  sum.M_fin4: hydro4.M

inputs:
  P4: {to: "cpg.P[3]", unit: deg, start: 0, min: -90, max: 90, description: dorsal amplitude}
  O4: {to: "cpg.O[3]", unit: deg, start: 0, min: -90, max: 90, description: dorsal offset}

outputs:
  zeta4: {from: "cpg.zeta[3]", unit: deg, description: dorsal fin angle}
