# Pectoral fins moved 8 cm aft (fin-frame origins at x = -0.02 m instead of +0.06 m).
name: robofish-aft-pectorals
extends: robofish.yaml
description: Prototype with the pectoral fins moved aft

blocks:
  fin1:
    params: {a: -0.02 m}
  fin2:
    params: {a: -0.02 m}
