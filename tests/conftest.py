import os
import tempfile

# Nothing may phone home from the test suite.
os.environ.setdefault("RERUN_ANALYTICS", "0")
os.environ.setdefault("RERUN_DISABLE_ANALYTICS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# The rerun CLI and viewer ignore RERUN_ANALYTICS; their analytics stay off only under CI.
os.environ.setdefault("CI", "1")
# The cost model caches this machine's probe rates; never in the user's home from a test.
os.environ.setdefault("INSBENCH_CACHE_DIR", tempfile.mkdtemp(prefix="insbench-cache-"))
