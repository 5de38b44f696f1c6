# Mapping for hc3b-run.d4rl.h5: D4RL keys, observations already in sgmorph's observation units.
mapping_version: 1
description: HalfCheetah hc3b in D4RL layout; observations = [5 global, then (q, qdot) per node].
robot: {env: halfcheetah, morphology: hc3b, design: [0.45, 0.35, 0.4]}
values: observation
episodes: {split: flags, flags: [terminals, timeouts]}   # a set flag is the last row of an episode
global:
  height:         {field: observations, index: 0}
  x_velocity:     {field: observations, index: 1}
  pitch:          {field: observations, index: 2}
  pitch_velocity: {field: observations, index: 3}
  z_velocity:     {field: observations, index: 4}
joints:
  nodes:
    bthigh: {position: {field: observations, index: 5}, velocity: {field: observations, index: 6}}
    bshin:  {position: {field: observations, index: 7}, velocity: {field: observations, index: 8}}
    fthigh: {position: {field: observations, index: 9}, velocity: {field: observations, index: 10}}
action:
  nodes:
    bthigh: {command: {field: actions, index: 0}}
    bshin:  {command: {field: actions, index: 1}}
    fthigh: {command: {field: actions, index: 2}}
reward: {field: rewards}
terminated: {field: terminals}
