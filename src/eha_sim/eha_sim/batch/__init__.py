"""The batch runner: one run in-process through the graph's own code, faster than real time."""
