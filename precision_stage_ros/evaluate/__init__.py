"""Running the model: the closed loop, from the objects or written out as one function. Imports model, params."""
