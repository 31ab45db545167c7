"""The result record: one method's result on one run, as the harness writes it to
``runs/<scenario id>/<seed>/<method>.json`` and the store and the outputs read it back.

Its JSON is the file's content: the fields below under their own names (``run`` and ``log``
only where there is one; ``role``, ``family`` and ``regressor`` only where the method
described itself, which records written before they were recorded never did), and in the file
``mac``, the MAC of the rest under the results folder's secret (insbench.store.checksum). A
record read from its file and written again gives the same JSON.
"""

from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class OutageMetrics:
    """One outage of a run in the outage protocol: when it starts and how long it lasts (s),
    and the method's errors over it (insbench.protocol.metrics.OUTAGE_METRICS: m, % of the
    distance travelled, NEES)."""

    start_s: float
    length_s: float
    end_h: float
    end_3d: float
    max_h: float
    rms_h: float
    rms_3d: float
    drift_pct: float
    nees_mean: float


# Written only where present: a run's draws and a recorded log's provenance exist on some
# runs, the method's description on the records written since it was recorded.
_OPTIONAL = ("run", "log")
_DESCRIBED = ("role", "family", "regressor")


@dataclass(frozen=True)
class ResultRecord:
    """One method's result on one run (insbench.harness.worker writes it).

    ``key`` is what makes it reusable (insbench.store.layout.result_key); ``role``,
    ``family`` and ``regressor`` are what the method declared of itself where it ran
    (insbench.protocol.api.Method), None on a record written before they were recorded or
    of a method that never started.
    """

    key: str
    code_hash: str
    method_code_hash: str | None
    scenario_id: str
    scenario: dict
    seed: int
    method: str
    params: dict
    training_precision: str | None
    status: str
    reference: bool
    leaky: bool
    n_params: int
    metrics: dict
    outage_metrics: tuple  # OutageMetrics per outage (outage protocol)
    timing: dict
    info: dict
    error: str
    run: dict | None = None  # what the run's simulation drew (Run.facts)
    log: dict | None = None  # a recorded log's provenance
    role: str | None = None
    family: str | None = None
    regressor: str | None = None

    def to_json(self):
        """The record's JSON object (its file's, but for the MAC: insbench.store.checksum)."""
        body = {f.name: getattr(self, f.name) for f in fields(self)}
        body["outage_metrics"] = [asdict(o) for o in self.outage_metrics]
        for name in _OPTIONAL:
            if body[name] is None:
                del body[name]
        if self.role is None:
            for name in _DESCRIBED:
                del body[name]
        return body

    @classmethod
    def unread(cls, method, status):
        """What the tables show of a result they cannot use: none stored ("missing"), or one
        of other code or another spec ("stale")."""
        values = dict.fromkeys(f.name for f in fields(cls))
        values |= {k: {} for k in ("scenario", "params", "metrics", "timing", "info")}
        return cls(**values | {"method": method, "status": status, "outage_metrics": ()})

    @classmethod
    def from_json(cls, obj):
        """The record of a JSON object written by to_json (or by the code before it); its
        MAC is checked by whoever read the file (insbench.store.layout)."""
        values = {f.name: obj.get(f.name) for f in fields(cls)}
        values["outage_metrics"] = tuple(OutageMetrics(**o) for o in obj.get("outage_metrics", ()))
        return cls(**values)
