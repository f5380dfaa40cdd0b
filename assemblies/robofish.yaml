# The paper's prototype, Table III as read in docs/model.md.  Fins: 1 left pectoral, 2 right, 3 caudal.
name: robofish
description: Fin-actuated robotic fish of the paper (two pectoral fins, one caudal fin, CPG drive)
blocks:
  cpg: {type: CPG, structure: {n: 3}, params: {kappa: [3 1/s, 3 1/s, 3 1/s], nu: [3 1/s, 3 1/s, 3 1/s]}}  # eq. 1
  fin1: {type: PectoralFin, params: {side: -1, a: 0.06 m, b: 0.05 m, c: 0.0 m, r_x: 0.03 m, r_y: 0.05 m, z_sign: -1}}
  fin2: {type: PectoralFin, params: {side: 1, a: 0.06 m, b: 0.05 m, c: 0.0 m, r_x: 0.03 m, r_y: 0.05 m, z_sign: -1}}
  fin3: {type: CaudalFin, params: {a: 0.10 m, b: 0.0 m, c: 0.0 m, r_c: 0.14 m}}
  hydro1: {type: FinHydrodynamics, replaceable: true, params: {rho: 1000 kg/m^3, S: 0.0056 m^2, c_L1: 0.5, c_L2: -0.2, c_D0: 0.1, c_D1: 0.0, c_D2: 2.5}}
  hydro2: {type: FinHydrodynamics, replaceable: true, params: {rho: 1000 kg/m^3, S: 0.0056 m^2, c_L1: 0.5, c_L2: -0.2, c_D0: 0.1, c_D1: 0.0, c_D2: 2.5}}
  hydro3: {type: FinHydrodynamics, replaceable: true, params: {rho: 1000 kg/m^3, S: 0.00875 m^2, c_L1: 0.8, c_L2: -0.2, c_D0: 0.1, c_D1: 0.0, c_D2: 2.5}}
  hull: {type: BodyHydrodynamics, params: {rho: 1000 kg/m^3, C_D: 0.672, A: [0.030 m^2, 0.050 m^2, 0.050 m^2], C_w: [0.015 N*m*s, 0.010 N*m*s, 0.020 N*m*s],
    C_v: [0.025 m, 0.050 m, 0.050 m], strike_model: 1, eps: 0.01 m/s}}  # eqs. 14-16; strike_model 0 off, 1 canonical a·|b|/(b²+ε²), 2 literal
  weight: {type: GravityBuoyancy, params: {m: 3.093 kg, g: 9.8 m/s^2, r_b: [0 m, 0 m, -0.005 m], buoyancy: 1.0}}  # eqs. 12-13
  body: {type: RigidBody, params: {mass: [2.517 kg, 6.257 kg, 6.257 kg], inertia: [0.021 kg*m^2, 0.102 kg*m^2, 0.102 kg*m^2]}}
connectors: {motion: body.motion, pose: [body.position, body.q]}   # for the user of a fish as a component
connections:                           # destination: source; connectors join their ports by name
  fin1.drive: cpg.drive[0]             # (zeta, zeta_dot) of oscillator 0
  fin2.drive: cpg.drive[1]
  fin3.drive: cpg.drive[2]
  fin1.motion: body.motion             # (V, omega)
  fin2.motion: body.motion
  fin3.motion: body.motion
  hull.motion: body.motion
  hydro1.fin: fin1.fin                 # (r, v, n)
  hydro2.fin: fin2.fin
  hydro3.fin: fin3.fin
  weight.q: body.q
  body.wrench: [hydro1.wrench, hydro2.wrench, hydro3.wrench, hull.wrench, weight.wrench]   # (F, M), summed
inputs:                                # the CPG commands, as the paper states them; several names: one per element
  f: {to: cpg.f, unit: Hz, start: 0, min: 0, max: 5, description: beat frequency}
  P1 P2 P3: {to: cpg.P, unit: deg, start: 0, min: -90, max: 90, description: [left pectoral amplitude, right pectoral amplitude, caudal amplitude]}
  O1 O2 O3: {to: cpg.O, unit: deg, start: 0, min: -90, max: 90, description: [left pectoral offset, right pectoral offset, caudal offset]}
outputs:                               # SI units, angles in degrees
  X Y Z: {from: body.position, unit: m, description: [inertial X, inertial Y, "inertial Z (depth, down positive)"]}
  q0 q1 q2 q3: {from: body.q, description: [attitude quaternion (scalar), "", "", ""]}
  roll pitch yaw: {from: body.euler, unit: deg, description: ["", nose up positive, ""]}
  Vx Vy Vz: {from: body.V, unit: m/s, description: [body-frame velocity, "", ""]}
  wx wy wz: {from: body.omega, unit: deg/s, description: [body-frame angular velocity, "", ""]}
  zeta1 zeta2 zeta3: {from: cpg.zeta, unit: deg, description: [left pectoral fin angle, right pectoral fin angle, caudal fin angle]}
