# Mapping for hc3b-run.csv: one row per state, with a time column.
mapping_version: 1
description: HalfCheetah hc3b log, one row per state, joint angles in degrees.
robot: {env: halfcheetah, morphology: hc3b, design: [0.45, 0.35, 0.4]}
time: {field: t, unit: s}               # remove for files without a time column (rows are steps)
episodes: {split: column, field: episode}
global:
  height:         {field: height, unit: m, relative_to_start: true}
  x_velocity:     {field: x_velocity, unit: m/s}
  pitch:          {field: pitch, unit: rad, range: [-3.2, 3.2]}
  pitch_velocity: {field: pitch_velocity, unit: rad/s}
  z_velocity:     {field: z_velocity, unit: m/s}
joints:
  position: "q_{joint}"                 # column templates; {joint} is the recorded joint name
  velocity: "dq_{joint}"
  unit: deg                             # velocities then default to deg/s
  nodes: {bthigh: bthigh_joint, bshin: bshin_joint, fthigh: fthigh_joint}
action:
  kind: normalised
  field: "a_{joint}"
  nodes: {bthigh: bthigh_joint, bshin: bshin_joint, fthigh: fthigh_joint}
reward: {field: reward}
