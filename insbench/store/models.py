"""Trained models in the results folder, reused across scored seeds and resumes.

In the outage protocol's cross reading a learned method trains on runs of their own seed
stream, so its model depends only on the scenario, the method's config, the training seeds
(the suite's salt picks them) and the code: not on the scored seed. It is trained once, kept
as ``models/<scenario id>/<method>-<key>.pt`` (torch.save of the state dict, the config and
the training record; written atomically) and loaded for every other seed and on a resume. A
change to any part of the key trains a new one.

Two workers that need the same model at once: the first takes ``<file>.lock`` and trains, the
second waits for the model (a lock older than STALE_LOCK_S is taken to be a dead worker's).
"""

import os
import time
from pathlib import Path

import torch

from .. import __version__
from ..sim.seeding import salt_fingerprint
from .atomic import atomic_path
from .layout import digest, scenario_id
from .provenance import code_hash

STALE_LOCK_S = 3600.0
_POLL_S = 1.0
# Execution settings, not the model's: a model trained on one thread serves a run on two.
_NOT_IN_KEY = ("n_threads",)


class ModelStore:
    """The ``models/`` folder of a results folder."""

    def __init__(self, out_dir):
        self.folder = Path(out_dir) / "models"

    def key_parts(self, method, scenario, salt):
        """What a model depends on: scenario, salt fingerprint, method and config, code."""
        config = {k: v for k, v in method.get_config().items() if k not in _NOT_IN_KEY}
        return {"scenario": scenario.to_dict(), "salt": salt_fingerprint(salt),
                "method": method.name, "config": config, "version": __version__,
                "code_hash": code_hash()}  # fmt: skip

    def path(self, method, scenario, salt):
        key = digest(self.key_parts(method, scenario, salt), 16)
        return self.folder / scenario_id(scenario) / f"{method.name}-{key}.pt"

    def fit_or_load(self, method, scenario, salt, fit):
        """Load the stored model into ``method`` or call ``fit()`` and store what it learned;
        returns "reused" or "trained"."""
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


class _lock:  # noqa: N801 -- used as a context manager, like open()
    """Exclusive creation of ``path.lock``; waits while another live holder has it."""

    def __init__(self, path):
        self.lock = Path(f"{path}.lock")

    def __enter__(self):
        self.lock.parent.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                os.close(os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                return self
            except FileExistsError:
                try:
                    if time.time() - self.lock.stat().st_mtime > STALE_LOCK_S:
                        self.lock.unlink(missing_ok=True)
                        continue
                except FileNotFoundError:
                    continue
                time.sleep(_POLL_S)

    def __exit__(self, *exc):
        self.lock.unlink(missing_ok=True)
