"""Trained models in the results folder, reused across scored seeds and resumes.

In the outage protocol's cross reading a learned method trains on runs of their own seed
stream, so its model depends only on the scenario, the method's config, the training seeds
(the suite's salt picks them) and the code: not on the scored seed. It is trained once, kept
as ``models/<scenario id>/<method>-<key>.pt`` (torch.save of the state dict, the config and
the training record; written atomically) and loaded for every other seed and on a resume. A
change to any part of the key trains a new one.

Two workers that need the same model at once: the first locks ``<file>.lock`` and trains, the
second waits for the model and loads it.

torch is imported where a model is saved or loaded, so the harness finds a model's path
(planning a suite) without it.
"""

import fcntl
from contextlib import contextmanager
from pathlib import Path

from .. import __version__
from ..sim.seeding import salt_fingerprint
from .atomic import atomic_path
from .layout import digest, scenario_id
from .provenance import code_hash, package_versions

# The libraries a trained model's numbers depend on.
_MODEL_PACKAGES = ("numpy", "torch", "scikit-learn")

# Execution settings, not the model's: a model trained on one thread serves a run on two.
_NOT_IN_KEY = ("n_threads",)


class ModelStore:
    """The ``models/`` folder of a results folder."""

    def __init__(self, out_dir):
        self.folder = Path(out_dir) / "models"

    def key_parts(self, method, scenario, salt):
        """What a model depends on: scenario, salt fingerprint, method and config, the precision
        it trains in, code, and the versions of the numerical libraries."""
        config = {k: v for k, v in method.get_config().items() if k not in _NOT_IN_KEY}
        if method.training_precision is not None:
            config.pop("precision", None)  # "auto" or not: the precision it resolved to counts
        versions = package_versions()
        return {"scenario": scenario.to_dict(), "salt": salt_fingerprint(salt),
                "method": method.name, "config": config,
                "training_precision": method.training_precision, "version": __version__,
                "code_hash": code_hash(),
                "packages": {p: versions.get(p) for p in _MODEL_PACKAGES}}  # fmt: skip

    def path(self, method, scenario, salt):
        key = digest(self.key_parts(method, scenario, salt), 16)
        return self.folder / scenario_id(scenario) / f"{method.name}-{key}.pt"

    def fit_or_load(self, method, scenario, salt, fit):
        """Load the stored model into ``method`` or call ``fit()`` and store what it learned;
        returns "reused" or "trained"."""
        import torch

        path = self.path(method, scenario, salt)
        with _lock(path):
            if path.exists():
                method.load_model_state(torch.load(path, weights_only=True)["state"])
                return "reused"
            fit()
            payload = {**self.key_parts(method, scenario, salt), "state": method.model_state()}
            with atomic_path(path) as tmp:
                torch.save(payload, tmp)
            return "trained"


@contextmanager
def _lock(path):
    """Hold an exclusive lock on ``path.lock`` (flock): a second worker blocks until the first
    has stored the model. The operating system releases it when its holder dies, so a killed
    worker never blocks a resume. (flock is local to a machine's file systems; on a cluster
    whose workers share a network folder two of them may both train the same model, which
    costs time but not correctness: the training is deterministic and the write atomic.)"""
    lock = Path(f"{path}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
