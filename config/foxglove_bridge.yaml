# Foxglove bridge (dsposer_ros/nodes/foxglove_bridge.py): the graph's topics to Foxglove over its
# WebSocket protocol where foxglove_bridge is not installed. Connect Foxglove to ws://127.0.0.1:8765.
/**:
  ros__parameters:
    host: 127.0.0.1               # this machine only; the protocol has no authentication
    port: 8765                    # foxglove_bridge's; 0: a free port (logged)
    topics: []                    # regular expressions (whole topic name); empty: every topic
    discovery_period_s: 0.5
    queue_depth: 10
