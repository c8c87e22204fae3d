rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 240225000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 32032
  topics_with_message_count:
  - topic_metadata:
      name: /w0/joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: ''
    message_count: 16016
  - topic_metadata:
      name: /w0/step
      type: liayn_msgs/msg/EnvStep
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: ''
    message_count: 16016
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - humanoid_expert_0.mcap
  files:
  - path: humanoid_expert_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
    duration:
      nanoseconds: 240225000000
    message_count: 32032
  custom_data:
    liayn_env: HumanoidZeroContacts
  ros_distro: jazzy
