"""Running suites: suite files and their expansion into runs, and the runner (local process
pool or Dask) that computes, stores, resumes and aggregates them."""
