"""The simulation engine: one robot in process (the runner), its metrics, N robots
in a batch (compiled kernel or robot by robot) and sweeps over parameters on Dask."""
