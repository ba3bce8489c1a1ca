# Sparse hand observations for one frame of the headset: both hands, each visible or not.

# stamp: capture time of the frame the observations come from.
# frame_id: the world frame in which all poses are expressed (e.g. "world").
std_msgs/Header header

HandObservation left
HandObservation right
