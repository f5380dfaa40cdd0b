# Two-fish schooling (leader and follower): fish1 swims open loop; fish2 is the heading-hold fish
# whose autopilot is steered by a pursuit block that reads fish1's position, so fish2 turns after
# fish1.  Commands: fish1.f, fish1.P3, fish1.O3, ... and fish2.f, fish2.P3 (its O3 is the autopilot's).
# There is no hydrodynamic coupling between the fish: fish2 follows what it sees, not fish1's wake.
name: leader-follower
description: Leader and follower; the follower's heading autopilot tracks the leader's position

blocks:
  fish1: {type: robofish}
  fish2: {type: robofish-heading-hold}
  pursuit: {type: Pursuit}

connections:
  pursuit.target: fish1.body.position[0:2]   # another fish's outputs, by their dotted names
  pursuit.own: fish2.body.position[0:2]
  fish2.yaw_ref: pursuit.yaw_ref             # the follower's set-point input, now wired

init:
  fish1: {X: 0.0, Y: 0.5, Z: 0.2}
  fish2: {X: -1.0, Y: 0.0}
