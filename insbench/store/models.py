"""Trained models in the results folder, reused across scored seeds and resumes.

In the outage protocol's cross reading a learned method trains on runs of their own seed
stream, so its model depends only on the scenario, the method's config, the training set
(the suite's salt and the training draw pick it: insbench.sim.seeding.training_fingerprint)
and the code: not on the scored seed. It is trained once in the method's process, sent back
as data (insbench.protocol.reply) and kept by the worker as
``models/<scenario id>/<method>-<key>.pt`` (torch.save of the state, the config and the
training record; written atomically, its MAC under the folder's secret beside it in
``<file>.mac``), then handed to the method's process for every other seed and on a resume. A
change to any part of the key trains a new one; a damaged or forged one is moved aside and
trained again (insbench.store.checksum).

Two workers that need the same model at once: the first locks ``<file>.lock`` and trains, the
second waits for the model and loads it.

torch is imported where a model is saved or loaded, so the harness finds a model's path
(planning a suite) without it.
"""

from collections.abc import Callable
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import NamedTuple

from .. import __version__
from ..protocol.reply import as_tensors
from .atomic import atomic_path
from .checksum import intact, seal, set_aside
from .layout import digest, inside, scenario_id
from .lock import file_lock
from .provenance import code_hash, method_code_hash, package_versions

# The libraries a trained model's numbers depend on.
_MODEL_PACKAGES = ("numpy", "torch", "scikit-learn")


class ModelStore:
    """The ``models/`` folder of a results folder. What it knows of a method is its
    ``model_facts`` (insbench.protocol.api: name, configuration, training precision), which
    a method process reports as data: the harness keys, loads and stores the models, and a
    method process never sees this folder."""

    def __init__(self, out_dir, trained_after=None):
        self.out_dir = Path(out_dir)
        self.folder = self.out_dir / "models"
        # A model stored before this time (epoch s) is trained again: ``--fresh``.
        self.trained_after = trained_after

    def key_parts(self, facts, scenario, training_fp):
        """What a model depends on: scenario, training set (``training_fp``, under the key
        "salt", as when the salt alone picked it), method and config, the precision it trains
        in, code, and the versions of the numerical libraries."""
        versions = package_versions()
        return {
            "scenario": scenario.training_dict(),
            "salt": training_fp,
            "method": facts["name"],
            "config": facts["config"],
            "training_precision": facts["training_precision"],
            "version": __version__,
            "code_hash": code_hash(),
            "method_code_hash": method_code_hash(facts["name"]),
            "packages": {p: versions.get(p) for p in _MODEL_PACKAGES},
        }

    def key(self, facts, scenario, training_fp):
        return digest(self.key_parts(facts, scenario, training_fp), 16)

    def path(self, facts, scenario, training_fp):
        key = self.key(facts, scenario, training_fp)
        # Proven against the results folder, not models/: a models/ that is a symbolic link
        # leads out of it.
        sid = scenario_id(scenario, training=True)
        return inside(self.out_dir, "models", sid, f"{facts['name']}-{key}.pt")

    def has(self, facts, scenario, training_fp):
        """Whether the model is stored, intact (its MAC and key hold) and current."""
        path = self.path(facts, scenario, training_fp)
        key = self.key(facts, scenario, training_fp)
        return intact(self.out_dir, path, key) and not self._stale(path)

    def _stale(self, path):
        return self.trained_after is not None and path.stat().st_mtime < self.trained_after

    @contextmanager
    def kept(self, facts, scenario, training_fp):
        """Hold the model's lock (two workers that need it at once: the second waits for the
        first's) and yield a Kept: the stored state, or None where it must be trained, and
        ``store`` for the state trained. A stored model that fails its MAC, or that torch
        cannot read, is moved aside and trained again."""
        import torch

        parts = self.key_parts(facts, scenario, training_fp)
        path, key = self.path(facts, scenario, training_fp), digest(parts, 16)
        with file_lock(path):
            if path.exists() and not intact(self.out_dir, path, key):
                set_aside(path, "stored model fails its MAC")
            state = None
            if path.exists() and not self._stale(path):
                try:
                    state = torch.load(path, weights_only=True)["state"]
                except Exception as exc:  # intact but unreadable: another torch, say
                    set_aside(path, f"stored model unreadable ({type(exc).__name__}: {exc})")
            yield Kept(state, partial(_store, self.out_dir, path, key, parts))


def _store(out_dir, path, key, parts, state):
    """Write a trained model's state (as a method process sends it: arrays for its tensors)
    with its key's parts, then its MAC."""
    import torch

    with atomic_path(path) as tmp:
        torch.save({**parts, "state": as_tensors(state)}, tmp)
    seal(out_dir, path, key)


class Kept(NamedTuple):
    """A kept model under its lock: its stored ``state`` (None: to be trained) and
    ``store(state)`` for the one trained."""

    state: object
    store: Callable
