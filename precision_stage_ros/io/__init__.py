"""I/O: topics and message shapes, CDR, message definitions, MCAP writing and reading, offline logs. Imports evaluate, model, params."""
