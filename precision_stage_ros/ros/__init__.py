"""The ROS 2 nodes: thin adapters that run the core in lock-step over DDS."""
