"""Many runs: parameter sweeps, their Dask runner, and the comparison of controllers."""
