"""The configuration: the schema engine and its table declarations, the spec classes and the
Scenario, loaded and validated once (no sockets, no compiled code)."""
