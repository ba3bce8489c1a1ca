# Bag player (dsposer_ros/nodes/bag_player.py): `ros2 bag play` where rosbag2 is missing.
/**:
  ros__parameters:
    bag: ""
    rate: 1.0                     # <= 0: as fast as possible
    loop: false
    publish_clock: true
    wait_for_subscribers_s: 0.0
    start_delay_s: 0.0
    queue_depth: 1000
