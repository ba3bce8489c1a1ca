"""Converters from motion data (BVH, AMASS, Ego-Exo4D) to rosbag2 MCAP bags.

Every bag has the same topics (see :mod:`dsposer_ros.bags.converters.common`); each module exposes
``convert_<kind>(inputs..., output_bag, ...)`` for the ``dsposer convert <kind>`` command.
"""
