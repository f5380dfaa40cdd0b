# Tail-only fish: the pectoral fins are removed; a one-oscillator CPG drives the caudal fin.
name: robofish-tail-only
extends: robofish.yaml
description: Caudal fin only (no pectoral fins)

blocks:
  fin1: null
  fin2: null
  hydro1: null
  hydro2: null
  cpg:
    structure: {n: 1}
    params: {kappa: [3 1/s], nu: [3 1/s], mu: [0 1/s], phi: [0]}

connections:                 # the removed fins' wrenches leave the body's sum with them
  fin3.drive: cpg.drive[0]

inputs:
  P1: null
  P2: null
  O1: null
  O2: null
  P3: {to: "cpg.P[0]", unit: deg, start: 0, min: -90, max: 90, description: caudal amplitude}
  O3: {to: "cpg.O[0]", unit: deg, start: 0, min: -90, max: 90, description: caudal offset}

outputs:
  zeta1: null
  zeta2: null
  zeta3: {from: "cpg.zeta[0]", unit: deg, description: caudal fin angle}
