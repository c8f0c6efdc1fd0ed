"""Parameters and scenarios: the schema, value types and params files.

Imports only errors.
"""
