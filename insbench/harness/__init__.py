"""Running suites: suite files and their expansion into runs, and the runner (its plan, the
worker that computes a run, the local process or Dask pools, the manifest) that computes,
stores, resumes and aggregates them."""
