rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 59900000000
  files:
  - duration:
      nanoseconds: 59900000000
    message_count: 13200
    path: quick-bag.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 13200
  relative_file_paths:
  - quick-bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 600
    topic_metadata:
      name: /traffic/snapshot
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/TrafficSnapshot
      type_description_hash: 
        RIHS01_b721043c2d14942e03bbf2e7a51d4450783254d77b14d7ecb6e6a090abff737b
  - message_count: 600
    topic_metadata:
      name: /clock
      offered_qos_profiles: []
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_0/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_0/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_1/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_1/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_2/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_2/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_3/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_3/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_4/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_4/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_5/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_5/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_6/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_6/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_7/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_7/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_8/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_8/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_9/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/VehicleState
      type_description_hash: 
        RIHS01_6d2d1c85e96e601aad0f8765586720a03522a72e1d231ad3f2ead6265effc963
  - message_count: 600
    topic_metadata:
      name: /vehicles/av_9/cmd_accel
      offered_qos_profiles: []
      serialization_format: cdr
      type: cf_msgs/msg/AccelCommand
      type_description_hash: 
        RIHS01_d52322589b4421e4d1992917c84d6909cc9d50b19e4d68a53b92f484b5345c45
  version: 9
