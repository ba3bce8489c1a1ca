# Bag recorder (dsposer_ros/nodes/bag_recorder.py): `ros2 bag record -s mcap` where rosbag2 is missing.
/**:
  ros__parameters:
    output: ""
    overwrite: false
    discovery_period_s: 0.5
    max_messages: 0
    flush_period_s: 0.5           # what a SIGKILL can lose at most (the current chunk)
