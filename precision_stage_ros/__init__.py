"""precision_stage_ros: adaptive control of a high-precision motion stage on ROS 2.

The numeric core (every module at this level) is ROS-free; the ROS 2 nodes
live in :mod:`precision_stage_ros.ros` and are thin adapters over it.
"""

__version__ = "0.1.0"
