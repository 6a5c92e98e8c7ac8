"""The run: a scenario made a system of slaves, stepped by the master's algorithm and loop."""
