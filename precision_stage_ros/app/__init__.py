"""The applications: the precision-stage CLI and the process pipeline.

They may import every layer; the ROS adapters only lazily (inside a function).
"""
