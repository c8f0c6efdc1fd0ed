"""I/O: topics and message shapes, CDR, message definitions, MCAP writing and reading.

Imports evaluate, model and params (the offline log takes a simulation's trace).
"""
