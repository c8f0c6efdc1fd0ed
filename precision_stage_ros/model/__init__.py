"""The model, ROS-free: plant, encoder, reference, control law, safety, metrics.

Imports params.
"""
