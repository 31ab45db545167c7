"""The suites insbench ships (smoke, paper, full), as TOML files read through
importlib.resources; installed as ``insbench.suites``."""
