"""The ``itech-arm`` command line: thin wrappers that parse, call a task and print."""
