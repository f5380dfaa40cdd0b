# The prototype with the waterjet strike moment (eq. 16) switched off.
name: robofish-no-strike
extends: robofish.yaml
description: Prototype without the eq. 16 waterjet strike moment

blocks:
  hull:
    params: {strike_model: 0}
