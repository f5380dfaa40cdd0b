# Depth hold: a 20 Hz PID on the pressure sensor's depth drives both pectoral offsets (O1 = O2).
# The pectorals must flap for their offset to act: f and P1 = P2 stay commands (default 2 Hz, 30 deg).
# depth_ref [m] is a new system input (an FMU input); O1, O2 are taken over by the controller.
name: robofish-depth-hold
extends: robofish-sensors.yaml
description: Closed-loop depth hold through the pectoral offsets (pressure sensor feedback)

blocks:
  depth:
    type: DepthHold
    structure: {rate: 20, offset: 0}
    # gains in rad of fin offset: kp 26.18 rad/m = 1500 deg/m, ki 1 deg/(m s), kd 300 deg s/m
    params: {kp: 26.18, ki: 0.01745, kd: 5.236, rate_tau: 1 s, out_min: -90 deg, out_max: 90 deg}
  offsets:
    type: Mux
    structure: {names: [O1, O2, O3], unit: rad}

connections:
  depth.depth: pressure.depth
  offsets.O1: depth.offset
  offsets.O2: depth.offset
  cpg.O: offsets.y

inputs:
  O1: null
  O2: null
  O3: {to: offsets.O3, unit: deg, start: 0, min: -90, max: 90, description: caudal offset}
  f:  {to: cpg.f, unit: Hz, start: 2, min: 0, max: 5, description: beat frequency}
  P1: {to: "cpg.P[0]", unit: deg, start: 30, min: -90, max: 90, description: left pectoral amplitude}
  P2: {to: "cpg.P[1]", unit: deg, start: 30, min: -90, max: 90, description: right pectoral amplitude}
  depth_ref: {to: depth.depth_ref, unit: m, start: 0.2, min: 0, max: 0.9, description: depth set-point (tank 0.9 m deep)}

outputs:
  O_pect: {from: "depth.offset[0]", unit: deg, description: controller's pectoral offset O1 = O2}
