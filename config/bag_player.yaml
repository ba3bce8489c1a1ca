# Bag player (dsposer_ros/nodes/bag_player.py): `ros2 bag play` where rosbag2 is missing.
/**:
  ros__parameters:
    bag: ""
    rate: 1.0                     # <= 0: as fast as possible
    loop: false
    publish_clock: true
    wait_for_subscribers_s: 0.0
    wait_min_subscribers: 1       # subscribers each waited topic needs (2: two nodes share it)
    wait_for_topics: []           # topics to wait for subscribers on; empty: every played topic
    wait_settle_s: 0.5            # then until no subscriber has joined for this long
    start_delay_s: 0.0
    queue_depth: 1000
    flow:                         # flow control: never run further ahead of the graph than this
      progress_topics: []         # e.g. [/hands/observations, /hands/imputed]; empty: off
      max_lead_s: [1.0]           # bag time ahead of the graph's newest answer: one per topic
                                  # (short for per-frame answers, > a stride for windows) or one
      pause_s: 0.25               # after a longer pause in the bag the lead counts afresh
      stall_timeout_s: 2.0        # no answer this long: play on unpaced until one comes
