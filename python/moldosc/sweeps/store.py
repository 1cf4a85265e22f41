"""A sweep's results on disk: written as they come, complete at the end.

While a sweep runs, each finished batch is one small Parquet file in
``FILE.parquet.parts/`` (written aside and renamed, so a part is whole or
absent), beside ``sweep.json``, the sweep's specification. An interrupted
sweep leaves that folder; ``--resume`` reads which samples it holds and
computes only the others. When every sample has its row, the parts become
``FILE.parquet`` (one row per sample, in sample order, the specification
and the columns' units in its metadata) and the folder is removed.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from moldosc.errors import ConfigError
from moldosc.io import atomic_paths
from moldosc.sweeps.evaluate import STATUSES, SweepSpec

__all__ = ["SweepStore", "parts_of", "schema_of"]

MANIFEST = "sweep.json"
LOCK = ".lock"


def schema_of(spec: SweepSpec):
    """The Parquet schema of ``spec``'s table: a type per column, its unit as the field's metadata."""
    import pyarrow as pa

    from moldosc.sweeps.space import key_info

    integer_keys = {k for k in spec.space.keys if key_info(k).integer}
    fields = []
    for name, unit in spec.columns:
        if name in ("sample", "seed") or name in integer_keys:
            kind = pa.int64()
        elif name in ("status", "error", "orbit_error"):
            kind = pa.string()
        elif name == "stable":
            kind = pa.bool_()
        elif name in ("poles_real", "poles_imag"):
            kind = pa.list_(pa.float64())
        else:
            kind = pa.float64()
        fields.append(pa.field(name, kind, metadata={"unit": unit}))
    return pa.schema(fields, metadata={"moldosc.sweep": spec.to_json()})


def parts_of(out: str | os.PathLike) -> Path:
    """The folder of an unfinished sweep's parts beside its table ``out``."""
    out = Path(out)
    return out.with_name(out.name + ".parts")


class SweepStore:
    """The parts folder of a sweep written to ``out``."""

    def __init__(self, out: str | os.PathLike, spec: SweepSpec, samples: int):
        self.out = Path(out)
        self.parts = parts_of(self.out)
        self.spec = spec
        self.samples = samples
        self.schema = schema_of(spec)
        # The parts carry no metadata: the specification is sweep.json's, once, and the finished table's.
        self.part_schema = self.schema.remove_metadata()

    def open(self, resume: bool) -> set[int]:
        """Start the folder (or find it again with ``resume``); returns the samples it already holds."""
        manifest = self.parts / MANIFEST
        if self.parts.exists() and not resume:
            raise ConfigError(f"out = {str(self.out)!r}: an interrupted sweep's rows are in {str(self.parts)!r}; give "
                              "--resume to complete it, or remove that folder to start again", key="out")
        if not self.parts.exists():
            if resume:
                raise ConfigError(f"resume: there is no interrupted sweep at {str(self.parts)!r} to complete; leave "
                                  "--resume out to run the sweep", key="resume")
            try:
                self.parts.mkdir(parents=True)
            except FileExistsError:
                raise ConfigError(f"out = {str(self.out)!r}: another sweep started writing it at the same moment",
                                  key="out") from None
            self._lock()
            with atomic_paths([manifest]) as [tmp]:
                tmp.write_text(self.spec.to_json())
            return set()
        self._lock()
        try:
            earlier = SweepSpec.from_json(manifest.read_text())
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            raise ConfigError(f"resume: {str(manifest)!r} is not a sweep's specification ({exc})",
                              key="resume") from None
        if earlier.to_json() != self.spec.to_json():
            raise ConfigError(f"resume: the interrupted sweep in {str(self.parts)!r} is another sweep "
                              f"({_difference(earlier, self.spec)}); give the same command, or remove the folder",
                              key="resume")
        return self.done()

    def _lock(self) -> None:
        """Hold the folder for this process: two sweeps completing one folder would both compute, and the first
        to finish would remove it under the other."""
        import fcntl

        self._held = open(self.parts / LOCK, "a")  # noqa: SIM115 (held until the process ends or finish())
        try:
            fcntl.flock(self._held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._held.close()
            raise ConfigError(f"out = {str(self.out)!r}: another sweep is writing {str(self.parts)!r} now; wait for "
                              "it, or stop it", key="out") from None

    def _read(self, part: Path):
        """A part, checked: this sweep's columns, samples of this sweep; else a :class:`ConfigError` naming it."""
        import pyarrow.parquet as pq

        def refuse(why: str) -> ConfigError:
            return ConfigError(f"resume: {str(part)!r} is not a part of this sweep ({why}); remove it, and --resume "
                               "computes its samples again", key="resume")

        try:
            table = pq.read_table(part)
        except (OSError, ValueError) as exc:  # pyarrow's ArrowInvalid is a ValueError
            raise refuse(f"not Parquet: {str(exc)[:120]}") from None
        if not table.schema.remove_metadata().equals(self.part_schema):
            raise refuse("its columns differ")
        if table.column("sample").null_count or table.column("status").null_count:
            raise refuse("a row without its sample or status")
        unknown = set(table.column("status").to_pylist()) - set(STATUSES)
        if unknown:
            raise refuse(f"status {sorted(unknown)[0]!r} is none of {', '.join(STATUSES)}")
        index = table.column("sample").to_numpy()
        outside = index[(index < 0) | (index >= self.samples)]
        if outside.size:
            raise refuse(f"sample {int(outside[0])} is not one of the {self.samples}")
        return table

    def done(self) -> set[int]:
        held: set[int] = set()
        for part in sorted(self.parts.glob("part-*.parquet")):
            held.update(self._read(part).column("sample").to_pylist())
        return held

    def write(self, rows: Sequence[dict[str, Any]]) -> None:
        """One finished batch, whole or not at all."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not rows:
            return
        table = pa.Table.from_pylist(list(rows), schema=self.part_schema)
        part = self.parts / f"part-{rows[0]['sample']:09d}-{uuid.uuid4().hex[:8]}.parquet"
        with atomic_paths([part]) as [tmp]:
            pq.write_table(table, tmp)

    def finish(self):
        """Every sample's row from the parts, written to ``out``; the parts removed. Returns the table."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        names = sorted(self.parts.glob("part-*.parquet"))
        parts = [self._read(p) for p in names]
        table = pa.concat_tables(parts) if parts else self.part_schema.empty_table()
        # In sample order; a batch finished twice (computed again after an interruption caught its part being
        # written) counts once, if both say the same.
        index = table.column("sample").to_numpy()
        _, first = np.unique(index, return_index=True)
        if len(first) < len(index):
            self._same_twice(table, index, first, [n for n, p in zip(names, parts) for _ in range(len(p))])
        table = table.take(pa.array(first, pa.int64()))
        missing = self.samples - len(table)
        if missing:
            raise ConfigError(f"out = {str(self.out)!r}: {missing} of {self.samples} samples have no row; run again "
                              "with --resume to compute them", key="out")
        table = table.replace_schema_metadata(self.schema.metadata).cast(self.schema)
        with atomic_paths([self.out]) as [tmp]:
            pq.write_table(table, tmp)
        shutil.rmtree(self.parts, ignore_errors=True)
        self._held.close()
        return table

    @staticmethod
    def _same_twice(table, index: np.ndarray, first: np.ndarray, sources: list[Path]) -> None:
        """A sample held twice must have one row: two different ones are parts that are not this sweep's."""
        kept = {int(index[i]): int(i) for i in first}
        for i, sample in enumerate(index):
            j = kept[int(sample)]
            if i != j and _row_text(table, i) != _row_text(table, j):
                raise ConfigError(f"resume: sample {int(sample)} has two different rows, in {str(sources[j])!r} and "
                                  f"{str(sources[i])!r}; remove the one that is not this sweep's", key="resume")


def _row_text(table, i: int) -> str:
    return json.dumps(table.slice(i, 1).to_pylist()[0], default=str, sort_keys=True)


def _difference(a: SweepSpec, b: SweepSpec) -> str:
    da, db = json.loads(a.to_json()), json.loads(b.to_json())
    for key in sorted(set(da) | set(db)):
        if da.get(key) != db.get(key):
            return f"its {key} differs"
    return "it differs"
