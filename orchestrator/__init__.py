"""The orchestrator: the CLI, the in-process engine, the distributed launcher, results and reports."""
