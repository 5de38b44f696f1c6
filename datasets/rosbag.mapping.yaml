# Mapping for the ROS 2 bags hc3b-run.db3-bag/ and hc3b-run.mcap-bag/ (same content, two storage plugins).
mapping_version: 1
description: HalfCheetah hc3b recorded with JointState (4x control rate), Imu (3x), Odometry and a custom command topic.
robot: {env: halfcheetah, morphology: hc3b, design: [0.45, 0.35, 0.4]}
types:                                  # custom message types, from .msg files next to this mapping
  - {name: sgmorph_msgs/msg/MotorCommand, file: MotorCommand.msg}
time: {source: bag}                     # the bag receive time ("header": each message's header.stamp)
episodes: {split: gap, gap_s: 0.5}      # a pause of more than 0.5 s on /joint_states starts a new episode
global:
  height:         {topic: /odom, field: pose.pose.position.z, unit: m, relative_to_start: true, range: [0, 3]}
  x_velocity:     {topic: /odom, field: twist.twist.linear.x, unit: m/s, range: [-20, 20]}
  pitch:          {topic: /imu, field: orientation, derive: quaternion_pitch}   # ROS order x, y, z, w
  pitch_velocity: {topic: /imu, field: angular_velocity.y, unit: rad/s}
  z_velocity:     {topic: /odom, field: twist.twist.linear.z, unit: m/s}
joints:
  topic: /joint_states                  # sensor_msgs/JointState: arrays indexed by its name field
  position: position
  velocity: velocity
  unit: rad
  zero: rest                            # 0 rad = the node's rest angle, as in the simulator
  range: [-1.5, 1.5]
  nodes: {bthigh: bthigh_joint, bshin: bshin_joint, fthigh: fthigh_joint}   # graph node: recorded joint
action:
  kind: normalised                      # commands already in [-1, 1]
  topic: /motor_command
  field: command
  nodes: {bthigh: bthigh_joint, bshin: bshin_joint, fthigh: fthigh_joint}
reward: {topic: /reward, field: data}   # or {compute: locomotion}: max(v_x / 10, 0), -1 on a fall
terminated: {compute: pitch}            # |pitch| > the family's max_abs_pitch ends the episode
