"""Trained models in the results folder, reused across scored seeds and resumes.

In the outage protocol's cross reading a learned method trains on runs of their own seed
stream, so its model depends only on the scenario, the method's config, the training set
(the suite's salt and the training draw pick it: insbench.sim.seeding.training_fingerprint)
and the code: not on the scored seed. It is trained once, kept
as ``models/<scenario id>/<method>-<key>.pt`` (torch.save of the state dict, the config and
the training record; written atomically, its checksum beside it in ``<file>.sha256``) and
loaded for every other seed and on a resume. A change to any part of the key trains a new one;
a damaged one is moved aside and trained again (insbench.store.checksum).

Two workers that need the same model at once: the first locks ``<file>.lock`` and trains, the
second waits for the model and loads it.

torch is imported where a model is saved or loaded, so the harness finds a model's path
(planning a suite) without it.
"""

from pathlib import Path

from .. import __version__
from .atomic import atomic_path
from .checksum import intact, seal, set_aside
from .layout import digest, inside, scenario_id
from .lock import file_lock
from .provenance import code_hash, method_code_hash, package_versions

# The libraries a trained model's numbers depend on.
_MODEL_PACKAGES = ("numpy", "torch", "scikit-learn")

# Execution settings, not the model's: a model trained on one thread serves a run on two.
_NOT_IN_KEY = ("n_threads",)


class ModelStore:
    """The ``models/`` folder of a results folder."""

    def __init__(self, out_dir, trained_after=None):
        self.out_dir = Path(out_dir)
        self.folder = self.out_dir / "models"
        # A model stored before this time (epoch s) is trained again: ``--fresh``.
        self.trained_after = trained_after

    def key_parts(self, method, scenario, training_fp):
        """What a model depends on: scenario, training set (``training_fp``, under the key
        "salt", as when the salt alone picked it), method and config, the precision it trains
        in, code, and the versions of the numerical libraries."""
        config = {k: v for k, v in method.get_config().items() if k not in _NOT_IN_KEY}
        if method.training_precision is not None:
            config.pop(method.pinned, None)  # "auto" or not: the precision it resolved to counts
        versions = package_versions()
        return {
            "scenario": scenario.training_dict(),
            "salt": training_fp,
            "method": method.name,
            "config": config,
            "training_precision": method.training_precision,
            "version": __version__,
            "code_hash": code_hash(),
            "method_code_hash": method_code_hash(method.name),
            "packages": {p: versions.get(p) for p in _MODEL_PACKAGES},
        }

    def key(self, method, scenario, training_fp):
        return digest(self.key_parts(method, scenario, training_fp), 16)

    def path(self, method, scenario, training_fp):
        key = self.key(method, scenario, training_fp)
        # Proven against the results folder, not models/: a models/ that is a symbolic link
        # leads out of it.
        sid = scenario_id(scenario, training=True)
        return inside(self.out_dir, "models", sid, f"{method.name}-{key}.pt")

    def has(self, method, scenario, training_fp):
        """Whether the model is stored, intact (its checksum and key hold) and current."""
        path = self.path(method, scenario, training_fp)
        return intact(
            self.out_dir, path, self.key(method, scenario, training_fp)
        ) and not self._stale(path)

    def _stale(self, path):
        return self.trained_after is not None and path.stat().st_mtime < self.trained_after

    def fit_or_load(self, method, scenario, training_fp, fit):
        """Load the stored model into ``method`` or call ``fit()`` and store what it learned;
        returns "reused" or "trained". A stored model that fails its checksum, or that torch
        cannot read, is moved aside and trained again."""
        import torch

        path, key = (
            self.path(method, scenario, training_fp),
            self.key(method, scenario, training_fp),
        )
        with file_lock(path):
            if path.exists() and not intact(self.out_dir, path, key):
                set_aside(path, "stored model fails its checksum")
            if path.exists() and not self._stale(path):
                try:
                    state = torch.load(path, weights_only=True)["state"]
                except Exception as exc:  # intact but unreadable: another torch, say
                    set_aside(path, f"stored model unreadable ({type(exc).__name__}: {exc})")
                else:
                    method.load_model_state(state)
                    return "reused"
            fit()
            payload = {
                **self.key_parts(method, scenario, training_fp),
                "state": method.model_state(),
            }
            with atomic_path(path) as tmp:
                torch.save(payload, tmp)
            seal(self.out_dir, path, key)
            return "trained"
