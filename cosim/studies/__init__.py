"""Many runs: bisection of a bound, parameter sweeps on local processes or Dask, explain-bounds."""
