"""The configuration: the schema engine, the table declarations, the rules between tables, the
spec classes and the Scenario, loaded and validated once (no sockets, no compiled code)."""
