import os
import tempfile

import pytest

# Nothing may phone home from the test suite.
os.environ.setdefault("RERUN_ANALYTICS", "0")
os.environ.setdefault("RERUN_DISABLE_ANALYTICS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# The rerun CLI and viewer ignore RERUN_ANALYTICS; their analytics stay off only under CI.
os.environ.setdefault("CI", "1")
# The cost model caches this machine's probe rates; never in the user's home from a test.
os.environ.setdefault("INSBENCH_CACHE_DIR", tempfile.mkdtemp(prefix="insbench-cache-"))


@pytest.fixture(autouse=True)
def _fresh_method_code_hashes():
    """A test that registers a stand-in under a shipped method's name (monkeypatching the
    registry) leaves that name's plugin code hash cached in this process, which would key the
    next test's results differently from its workers': every test starts without it."""
    from insbench.store import provenance  # after the environment above is set

    provenance.method_code_hash.cache_clear()
