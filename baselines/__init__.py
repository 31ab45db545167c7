"""The baselines insbench ships (raw-ins, oracle, last-fix, ekf, ekf-sf), installed as
``insbench.baselines``. They are written as a plugin would be: against the public API
(``insbench``, ``insbench.nav`` for numerical kernels, ``insbench.validation`` for parameter
checks) and nothing else."""
