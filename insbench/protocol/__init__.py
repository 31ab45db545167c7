"""The benchmark's rules: the Method API (what a method sees and returns), the registry,
scenarios and their protocols, the metrics, and evaluate (the only place truth meets an
estimate)."""
