"""A real-time session's recording, streamed to disk while it runs.

Every :data:`FLUSH_S` the loop's new samples are taken from it and appended
to an HDF5 file (``/signals/NAME``, each with its unit; chunked, compressed,
flushed after each append, written in SWMR mode so that the file is
readable at every flush). The file is built beside the target, as
``STEM.XXXXXXXX.part.h5`` and renamed onto it when the session ends, with the
final status. A session stopped by a second signal, killed or crashed leaves
the partial file with every sample up to its last flush; a full disk stops
the stream, keeps what was written, and is reported, never a silent
truncation. The loop's memory holds only the samples since the last flush.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from pathlib import Path

import numpy as np

from moldosc import _core
from moldosc.errors import OutputError
from moldosc.io import file_mode

__all__ = ["FLUSH_S", "RecordingStream"]

#: Seconds between appends: what a crash can lose at most.
FLUSH_S = 1.0
#: Samples per HDF5 chunk (of each channel).
CHUNK = 1 << 14


class RecordingStream:
    """Streams ``realtime``'s recorded samples into ``path`` (see the module)."""

    def __init__(self, path: str | os.PathLike, realtime, channels: dict[str, str], attrs: dict[str, str]):
        import h5py

        self.target = Path(path)
        self.realtime = realtime
        self.samples = 0
        #: Why the stream stopped before the session did (a full disk), or None.
        self.failure: str | None = None
        # The format's suffix last, so that readers that go by it (`moldosc diagnose`) take the partial file.
        fd, name = tempfile.mkstemp(dir=self.target.parent, prefix=f"{self.target.stem}.",
                                    suffix=f".part{self.target.suffix}")
        os.close(fd)
        self.part = Path(name)
        try:
            self._file = h5py.File(self.part, "w", libver="latest")
            group = self._file.create_group("signals")
            self._datasets = []
            for channel, unit in channels.items():
                ds = group.create_dataset(channel, shape=(0,), maxshape=(None,), chunks=(CHUNK,), dtype="f8",
                                          compression="gzip")
                ds.attrs["unit"] = unit
                self._datasets.append(ds)
            self._file.attrs["moldosc_version"] = _core.__version__
            for key, value in attrs.items():
                self._file.attrs[key] = value
            self._file.swmr_mode = True
            self._file.flush()
        except OSError as exc:
            self.part.unlink(missing_ok=True)
            raise OutputError(f"cannot write {self.target}: {exc.strerror or exc}") from None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="moldosc-recording", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(FLUSH_S):
            self._append()

    def _append(self) -> None:
        if self.failure is not None:
            return
        data = self.realtime.take_recording()
        count = data.shape[1]
        if count == 0:
            return
        try:
            for ds, row in zip(self._datasets, data):
                ds.resize((self.samples + count,))
                ds[self.samples:] = np.ascontiguousarray(row)
            self._file.flush()
        except (OSError, ValueError) as exc:  # h5py raises OSError for a full disk, ValueError when closed
            self.failure = f"the recording stopped at sample {self.samples}: {exc}"
            return
        self.samples += count

    def halt(self) -> None:
        """Stop appending from the stream's thread (before the loop is stopped: the loop's handle may not be
        borrowed by two threads when one of them stops it); :meth:`close` appends the rest."""
        self._stop.set()
        self._thread.join()

    def close(self, status: dict) -> Path:
        """Append the last samples, store ``status`` and put the file in place.

        Raises
        ------
        OutputError
            When the stream stopped before (a full disk): the partial file keeps what was written, and the
            message says where.
        """
        self.halt()
        self._append()
        try:
            if self.failure is None:
                self._file.attrs["status"] = json.dumps(status)
                self._file.attrs["samples"] = self.samples
            self._file.close()
        except (OSError, ValueError) as exc:
            self.failure = self.failure or f"the recording could not be completed: {exc}"
        if self.failure is not None:
            raise OutputError(f"cannot write {self.target}: {self.failure}; the samples written until then are in "
                              f"{self.part}")
        os.chmod(self.part, file_mode())
        os.replace(self.part, self.target)
        return self.target
