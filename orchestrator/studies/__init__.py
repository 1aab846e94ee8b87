"""Many runs: sweeps (`sweep`), tuning (`tune`), regression against baselines (`regress`), model
conformance (`conformance`), each a resumable study (`study`) on a local pool or a Dask cluster (`executor`)."""
