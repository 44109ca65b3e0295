"""Templates written by ``bilateral init`` (package data)."""
