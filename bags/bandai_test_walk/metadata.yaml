rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  relative_file_paths:
  - bandai_test_walk.mcap
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  duration:
    nanoseconds: 6400000000
  message_count: 1158
  topics_with_message_count:
  - topic_metadata:
      name: /hmd/pose
      type: geometry_msgs/msg/PoseStamped
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
    message_count: 193
  - topic_metadata:
      name: /tf
      type: tf2_msgs/msg/TFMessage
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
    message_count: 193
  - topic_metadata:
      name: /hmd/imu
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 193
  - topic_metadata:
      name: /ground_truth/hands
      type: dsposer_msgs/msg/HandObservations
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_900ca8f846a0d1e750f034569fca42d854db808e4596cee25462749c43113a26
    message_count: 193
  - topic_metadata:
      name: /hands/device
      type: dsposer_msgs/msg/HandObservations
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_900ca8f846a0d1e750f034569fca42d854db808e4596cee25462749c43113a26
    message_count: 193
  - topic_metadata:
      name: /ground_truth/body
      type: dsposer_msgs/msg/BodyPose
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_5af6500f9b17c19e3a5aa6116f057f0f82254ee282a1e4a5ff2f34292f2b400f
    message_count: 193
  compression_format: ''
  compression_mode: ''
  files:
  - path: bandai_test_walk.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
    duration:
      nanoseconds: 6400000000
    message_count: 1158
  custom_data: null
  ros_distro: jazzy
