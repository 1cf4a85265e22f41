"""Parameter sweeps: every point of a space run and measured, on Dask.

:func:`sweep` prepares the nominal plant once (matching, filter design), checks
the whole space against the configuration's rules before any work, times one
sample to size the batches, and runs the rest where ``scheduler`` says,
writing each batch as it finishes (:mod:`moldosc.sweeps.store`). The result is
a :class:`SweepResult`: the table (pandas) and what it was made from.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from moldosc.analysis.summary import check_summarizable
from moldosc.config import PlantConfig
from moldosc.errors import ConfigError
from moldosc.io import check_output_path
from moldosc.limits import announce_long_work, check_disk
from moldosc.prepare import prepare
from moldosc.progress import ProgressReport, silent
from moldosc.stopping import saving
from moldosc.sweeps.cluster import batch_size, open_engine
from moldosc.sweeps.evaluate import (
    METRICS,
    SIMULATED,
    STATUSES,
    SweepSpec,
    check_values,
    empty_row,
    evaluate_batch,
)
from moldosc.sweeps.space import ParameterSpace
from moldosc.sweeps.store import SweepStore

__all__ = ["SweepResult", "check_space", "nominal_spec", "sweep"]

DEFAULT_METRICS = tuple(METRICS)


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """A finished sweep.

    Attributes
    ----------
    spec
        What was run.
    table
        One row per sample (a pyarrow Table; :meth:`frame` gives pandas).
    path
        The Parquet file it was written to (None: kept in memory).
    computed
        Samples computed by this call (the others came from an interrupted run).
    wall_s
        Wall time of this call [s].
    engine
        Where it ran.
    engine_start_s
        Of ``wall_s``, the time it took to start the engine (a local cluster's processes) or reach it [s].
    """

    spec: SweepSpec
    table: Any
    path: Path | None
    computed: int
    wall_s: float
    engine: str
    engine_start_s: float = 0.0

    def frame(self):
        """The table as a pandas DataFrame."""
        return self.table.to_pandas()

    @property
    def counts(self) -> dict[str, int]:
        found = Counter(self.table.column("status").to_pylist())
        return {s: found.get(s, 0) for s in STATUSES}

    def to_dict(self) -> dict[str, Any]:
        return {"samples": len(self.table), "computed": self.computed, "status": self.counts,
                "keys": self.spec.space.keys, "metrics": list(self.spec.metrics), "design": self.spec.design,
                "controller": self.spec.controller, "duration_s": self.spec.duration_s,
                "out": str(self.path) if self.path else None, "wall_s": self.wall_s, "engine": self.engine,
                "engine_start_s": self.engine_start_s}


def nominal_spec(plant: PlantConfig, space: ParameterSpace, *, metrics: Sequence[str] = DEFAULT_METRICS,
                 controller: str | None = None, design: str = "nominal", duration: float | None = None) -> SweepSpec:
    """The :class:`SweepSpec` of a sweep around ``plant``: matched and designed once, here."""
    prepared = prepare(plant, controller=controller, duration=duration)
    base = prepared.plant.with_section("operation", match_resonance=None)
    kind = controller or plant.operation.controller
    assert prepared.spec.duration_s is not None  # a batch spec
    if any(m in SIMULATED for m in metrics):
        # The rule `simulate` applies up front: a run too short for its summary gives no row worth computing.
        check_summarizable(prepared.spec.duration_s, prepared.plant)
    return SweepSpec(plant.name, base.model_dump(mode="json"), space, tuple(dict.fromkeys(metrics)), kind, design,
                     float(prepared.spec.duration_s))


def check_space(spec: SweepSpec, points: np.ndarray) -> None:
    """Every key at the lowest and the highest value the sweep gives it is a valid plant: a range that makes a
    parameter non-physical is refused before any work, naming the key and the value."""
    for j, key in enumerate(spec.space.keys):
        check_values(spec.nominal, key, (points[:, j].min(), points[:, j].max()))


def sweep(plant: PlantConfig, space: ParameterSpace, *, metrics: Sequence[str] = DEFAULT_METRICS,
          controller: str | None = None, design: str = "nominal", duration: float | None = None,
          out: str | Path | None = None, resume: bool = False, scheduler: Any = "local", workers: int | None = None,
          progress: ProgressReport = silent) -> SweepResult:
    """Run ``space`` around ``plant``.

    Parameters
    ----------
    plant
        The nominal configuration (matched and designed here once).
    space
        The grid or the samples.
    metrics
        Names of :data:`moldosc.sweeps.evaluate.METRICS`.
    controller
        ``p`` or ``imc`` (default ``operation.controller``).
    design
        ``nominal`` (filters designed at nominal, held fixed) or ``each``.
    duration
        Simulated seconds of each run (default: the nominal's settling time).
    out
        The Parquet file, written incrementally; None keeps the table in memory (no resume).
    resume
        Complete the interrupted sweep at ``out`` (the same sweep), computing only its missing samples.
    scheduler
        ``"local"`` (an embedded LocalCluster), ``"serial"``, a scheduler's
        :class:`~moldosc.sweeps.cluster.RemoteCluster` (``tls://HOST:PORT`` with certificates, or a trusted
        ``tcp://``) or a ``distributed.Client``.
    workers
        Worker processes of the local cluster (default: one per core).
    progress
        ``report(fraction, what)``.
    """
    start = time.perf_counter()
    if out is not None:
        check_output_path(out, "out", (".parquet",))
    spec = nominal_spec(plant, space, metrics=metrics, controller=controller, design=design, duration=duration)
    points = space.points()
    check_space(spec, points)
    if resume and out is None:
        raise ConfigError("resume needs out, the file of the interrupted sweep", key="resume")
    store = SweepStore(out, spec, len(points)) if out is not None else None
    rows: list[dict[str, Any]] = []
    clock = time.perf_counter()
    with open_engine(scheduler, workers) as engine:
        engine_start_s = time.perf_counter() - clock
        # The parts folder once the engine is there: an unreachable cluster leaves nothing behind.
        done = store.open(resume) if store is not None else set()
        todo = [i for i in range(len(points)) if i not in done]
        if todo:
            engine.announce(f"{len(todo)} of {len(points)} samples")
            progress(len(done) / len(points), f"{len(done)}/{len(points)} samples")
            # The first sample here: it times the batches (and a broken plant fails at once, not on every worker).
            clock = time.perf_counter()
            first, = evaluate_batch(spec.to_json(), [(todo[0], tuple(float(v) for v in points[todo[0]]))])
            per_sample = time.perf_counter() - clock
            if store is not None:
                _check_room(store, first, len(todo))
            announce_long_work(per_sample * len(todo) / engine.workers, f"the sweep of {len(todo)} samples on "
                               f"{engine.description}", "fewer samples, a shorter --duration, or more workers")
            rest = todo[1:]
            size = batch_size(len(rest), engine.workers, per_sample)
            batches = [[(i, tuple(float(v) for v in points[i])) for i in rest[b:b + size]]
                       for b in range(0, len(rest), size)]
            finished = len(done) + 1
            with _Parts(store, rows) as keep:
                keep([first])
                for batch_rows in engine.map(evaluate_batch, spec.to_json(), batches, _failed_rows(spec)):
                    keep(batch_rows)
                    finished += len(batch_rows)
                    progress(finished / len(points), f"{finished}/{len(points)} samples")
        description = engine.description
    if store is not None:
        table = store.finish()
    else:
        import pyarrow as pa

        from moldosc.sweeps.store import schema_of

        rows.sort(key=lambda r: r["sample"])
        table = pa.Table.from_pylist(rows, schema=schema_of(spec))
    return SweepResult(spec, table, Path(out) if out is not None else None, len(todo),
                       time.perf_counter() - start, description, engine_start_s)


#: Finished rows are written as one part when this many have come, or this long after the last part [s]: an
#: interruption loses at most that much work, and a sweep of a million samples is not a million files.
PART_ROWS = 5000
PART_SECONDS = 10.0


class _Parts:
    """Collects finished rows and writes them as parts (:data:`PART_ROWS`, :data:`PART_SECONDS`); what it holds
    when the block ends, normally or not, is written too. Without a store, the rows are kept in ``rows``."""

    def __init__(self, store: SweepStore | None, rows: list[dict[str, Any]]):
        self.store, self.rows = store, rows
        self.pending: list[dict[str, Any]] = []
        self.last = time.monotonic()

    def __enter__(self):
        return self.keep

    def keep(self, rows: list[dict[str, Any]]) -> None:
        if self.store is None:
            self.rows.extend(rows)
            return
        self.pending.extend(rows)
        if len(self.pending) >= PART_ROWS or time.monotonic() - self.last >= PART_SECONDS:
            self.flush()

    def flush(self) -> None:
        if self.store is not None and self.pending:
            self.store.write(self.pending)
        self.pending, self.last = [], time.monotonic()

    def __exit__(self, kind, error, trace) -> None:
        if kind is not None and issubclass(kind, KeyboardInterrupt):
            # The rows finished before the stop are what the stop leaves to keep (a second stop abandons them).
            with saving():
                self.flush()
        else:
            self.flush()


def _check_room(store: SweepStore, first: dict[str, Any], samples: int) -> None:
    """The table's parts and the finished table (both exist for a moment) fit the disk, estimated from a row."""
    # A row's JSON text: more than Parquet's compressed, typed columns take.
    per_row = len(json.dumps(first, default=str))
    check_disk(store.out, 2 * samples * per_row, f"the sweep's table of {samples} rows (about {per_row:.0f} bytes "
               "each, twice while its parts become the table)", "free space, write elsewhere, or sweep fewer samples",
               key="out")


def _failed_rows(spec: SweepSpec):
    def rows(batch, reason: str) -> list[dict[str, Any]]:
        out = []
        for index, values in batch:
            row = empty_row(spec, index, values)
            row.update(status="failed", error=reason)
            out.append(row)
        return out

    return rows
