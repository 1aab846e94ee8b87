"""Contracts every etswarm role speaks: the scenario model, the topology model, the gain design,
the error hierarchy, and (for the distributed runtime) message schemas and key expressions.

Nothing here does I/O apart from reading a scenario file, and nothing reads a clock."""
