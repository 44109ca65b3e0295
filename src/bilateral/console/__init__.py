"""The operator's console: a person drives the local robot from a web page, live."""
