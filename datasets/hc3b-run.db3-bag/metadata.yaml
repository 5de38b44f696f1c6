rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 3640000000
  files:
  - duration:
      nanoseconds: 3640000000
    message_count: 1606
    path: hc3b-run.db3-bag.db3
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 1606
  relative_file_paths:
  - hc3b-run.db3-bag.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 642
    topic_metadata:
      name: /joint_states
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 482
    topic_metadata:
      name: /imu
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 162
    topic_metadata:
      name: /odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 160
    topic_metadata:
      name: /motor_command
      offered_qos_profiles: []
      serialization_format: cdr
      type: sgmorph_msgs/msg/MotorCommand
      type_description_hash: 
        RIHS01_9a207ff1cce139bd8add0f20706b6f6a307f0e62e66c47224711204e59776bb3
  - message_count: 160
    topic_metadata:
      name: /reward
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float64
      type_description_hash: 
        RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
  version: 9
