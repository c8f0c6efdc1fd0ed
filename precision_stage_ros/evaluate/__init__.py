"""Running the model: the closed loop, over the objects or written out as one function.

Imports model and params.
"""
