rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  relative_file_paths:
  - bandai_test_egocentric.mcap
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  duration:
    nanoseconds: 7343333333
  message_count: 1547
  topics_with_message_count:
  - topic_metadata:
      name: /hmd/pose
      type: geometry_msgs/msg/PoseStamped
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
    message_count: 221
  - topic_metadata:
      name: /tf
      type: tf2_msgs/msg/TFMessage
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
    message_count: 221
  - topic_metadata:
      name: /camera/camera_info
      type: sensor_msgs/msg/CameraInfo
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
    message_count: 221
  - topic_metadata:
      name: /camera/image_raw/compressed
      type: sensor_msgs/msg/CompressedImage
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
    message_count: 221
  - topic_metadata:
      name: /ground_truth/hands
      type: dsposer_msgs/msg/HandObservations
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_900ca8f846a0d1e750f034569fca42d854db808e4596cee25462749c43113a26
    message_count: 221
  - topic_metadata:
      name: /ground_truth/hands_in_image
      type: dsposer_msgs/msg/HandObservations
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_900ca8f846a0d1e750f034569fca42d854db808e4596cee25462749c43113a26
    message_count: 221
  - topic_metadata:
      name: /ground_truth/body
      type: dsposer_msgs/msg/BodyPose
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_5af6500f9b17c19e3a5aa6116f057f0f82254ee282a1e4a5ff2f34292f2b400f
    message_count: 221
  compression_format: ''
  compression_mode: ''
  files:
  - path: bandai_test_egocentric.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
    duration:
      nanoseconds: 7343333333
    message_count: 1547
  custom_data: null
  ros_distro: jazzy
