# The plant of robofish/Schooling-v0: a leader on a scripted course and a learning follower, both
# open loop, so every command is a system input: leader.f, leader.P3, leader.O3, ... (the task
# drives them on its course) and follower.f, follower.P3, follower.O3 (the policy's actions).
# The follower uses the instrumented prototype, so obs="sensors" works too.
# There is no hydrodynamic coupling between the fish: the follower sees the leader, not its wake.
name: schooling
description: Leader on a scripted course and an instrumented follower (robofish/Schooling-v0)

blocks:
  leader: {type: robofish}
  follower: {type: robofish-sensors}

init:
  leader: {X: 0.0, Z: 0.4}
  follower: {X: -0.5, Z: 0.4}
