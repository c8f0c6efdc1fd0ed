"""Analysis of logs: log to scenario, signals, reports, replay, plots.

Imports io and the layers below it.
"""
