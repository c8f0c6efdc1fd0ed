"""Parameters and scenarios: the schema, value types, params files. Imports only errors."""
