rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 209920000000
  starting_time:
    nanoseconds_since_epoch: 1717000000000000000
  message_count: 10497
  topics_with_message_count:
  - topic_metadata:
      name: /w0/step
      type: liayn_msgs/msg/EnvStep
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 64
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
      type_description_hash: RIHS01_97537986ea75fc0befd55df6be9afd56f05ea7b81b787531b13721a66ea27715
    message_count: 10497
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - go2_trot_base_0.mcap
  files:
  - path: go2_trot_base_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1717000000000000000
    duration:
      nanoseconds: 209920000000
    message_count: 10497
  custom_data:
    liayn_env: go2_trot_base
  ros_distro: jazzy
