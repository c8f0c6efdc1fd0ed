"""Analysis of logs: log to scenario, signals, reports, replay, plots. Imports io and below."""
