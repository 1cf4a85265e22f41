"""What reading a recording may cost (moldosc.recordings): the memory a file needs is checked before it is
read, an HDF5 file's datasets are decoded only when asked for, and the fast reader of plain CSV tables reads
exactly what the careful reader reads."""

from __future__ import annotations

import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import given
from hypothesis import strategies as st

from moldosc import limits, recordings
from moldosc.errors import ConfigError
from moldosc.recordings import read_recording

#: Cells a plain table may hold, and a few that only the careful reader takes (or nobody does).
CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(min_value=-1.0, max_value=1.0).map(lambda x: f"{x:.3g}"),
    st.integers(-10**6, 10**6).map(str),
    st.sampled_from(["", " ", "nan", "NaN", " 1.5 ", "+.5", "-0", "1e-3", "1E3", "1_0", "1,5", "0x10", "١٢",
                     "e5", "1.5d3", "--1", "inf", "-Infinity", '"2"', "# 3", "1 2"]),
)


def _read_both(text: str) -> tuple[object, object]:
    """What read_recording gives for ``text`` as it is, and with the fast reader switched off."""
    outcomes = []
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "r.csv"
        path.write_text(text, encoding="utf-8")
        for careful in (False, True):
            with pytest.MonkeyPatch.context() as patch:
                if careful:
                    patch.setattr(recordings, "_plain_table", lambda *args: None)
                try:
                    rec = read_recording(path)
                    outcomes.append(({k: rec.columns[k] for k in rec.columns}, rec.units, list(rec.lines)))
                except ConfigError as exc:
                    outcomes.append(str(exc))
    return outcomes[0], outcomes[1]


@given(rows=st.lists(st.lists(CELLS, min_size=3, max_size=3), min_size=0, max_size=8),
       delimiter=st.sampled_from([",", ";", "\t"]), trailing=st.sampled_from(["", "\n", "\n\n", "\r\n"]))
def test_the_fast_csv_reader_reads_what_the_careful_one_reads(rows, delimiter, trailing):
    text = delimiter.join(["time [s]", "piston [mm]", "mold"]) + "\n"
    text += "\n".join(delimiter.join(row) for row in rows) + trailing
    fast, careful = _read_both(text)
    if isinstance(careful, str) or isinstance(fast, str):
        assert fast == careful
        return
    (fast_columns, fast_units, fast_lines), (careful_columns, careful_units, careful_lines) = fast, careful
    assert fast_units == careful_units and fast_lines == careful_lines
    assert fast_columns.keys() == careful_columns.keys()
    for name in fast_columns:
        np.testing.assert_array_equal(fast_columns[name], careful_columns[name])


def test_a_plain_table_is_read_by_the_fast_reader(tmp_path, monkeypatch):
    t = np.arange(1000) / 1000.0
    path = tmp_path / "r.csv"
    np.savetxt(path, np.column_stack([t, np.sin(t)]), delimiter=",", header="time [s],piston [mm]", comments="")
    seen = []
    real = recordings._plain_table
    monkeypatch.setattr(recordings, "_plain_table", lambda *a: seen.append(real(*a)) or seen[-1])
    rec = read_recording(path)
    assert seen and seen[0] is not None
    np.testing.assert_allclose(rec.get("piston", "piston", "position"), 1e-3 * np.sin(t), rtol=1e-15)
    assert rec.where(0) == "line 2"


def _small_memory(monkeypatch, size: float) -> None:
    monkeypatch.setattr(limits, "available_memory", lambda: int(size))


def test_a_csv_larger_than_memory_allows_is_refused_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "r.csv"
    path.write_text("time,piston\n" + "".join(f"{i},0\n" for i in range(1000)))
    _small_memory(monkeypatch, 10_000)
    with pytest.raises(ConfigError, match=r"reading .*r\.csv \(0.00\d+ MB of text\) needs .* GB, more than the "
                                          r"1e-05 GB of memory available: cut the recording"):
        read_recording(path)


def _hdf5_with_a_bomb(path: Path, bomb_samples: int) -> None:
    """Three signals and one dataset of zeros whose compressed chunks decode to ``8 × bomb_samples`` bytes."""
    t = np.arange(2000) / 1000.0
    with h5py.File(path, "w") as f:
        f["signals/time"] = t
        f["signals/piston"] = 1e-3 * np.sin(2 * np.pi * 4 * t)
        f["signals/mold"] = 1e-3 * np.sin(2 * np.pi * 4 * t)
        bomb = f.create_dataset("bomb", shape=(bomb_samples,), dtype=float, chunks=(2**20,), compression="gzip",
                                fillvalue=0.0)
        bomb[:2**20] = 0.0


def test_an_hdf5_dataset_is_decoded_only_when_asked_for(tmp_path, monkeypatch):
    path = tmp_path / "r.h5"
    _hdf5_with_a_bomb(path, 40_000_000)  # 320 MB decoded, a few kB on disk
    assert path.stat().st_size < 2_000_000
    asked = []
    real = recordings.check_memory
    monkeypatch.setattr(recordings, "check_memory", lambda need, what, *a, **k: asked.append(what) or
                        real(need, what, *a, **k))
    rec = read_recording(path)
    assert "bomb" in rec.names()
    piston, mold = rec.select([("piston", "piston", "position"), ("mold", "mold", "position")])
    assert piston.size == mold.size == 2000
    assert not any("bomb" in what for what in asked), asked
    _small_memory(monkeypatch, 100e6)
    with pytest.raises(ConfigError, match=r"column 'bomb' \(40000000 samples\) needs 0.32 GB, more than the 0.1 GB"):
        rec.get("bomb", "piston")


def test_an_hdf5_dataset_in_tiny_chunks_counts_the_memory_its_chunk_index_takes(tmp_path, monkeypatch):
    """HDF5 keeps ~4 kB per chunk while it reads a chunked dataset: 10⁶ samples in chunks of one took 4 GB
    against an estimate of 8 MB. The estimate counts the chunks, and the message says how it is stored."""
    import h5py

    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("piston", data=np.zeros(20_000), chunks=(1,))
        f.create_dataset("mold", data=np.zeros(20_000), chunks=(10_000,))
    rec = read_recording(path)
    _small_memory(monkeypatch, 50e6)
    assert rec.get("mold", "mold").size == 20_000  # 2 chunks: 0.16 MB and 8 kB
    with pytest.raises(ConfigError, match=r"column 'piston' \(20000 samples, in 20000 chunks\) needs 0.0821 GB, more "
                                          r"than the 0.05 GB .* or store it in larger chunks"):
        rec.get("piston", "piston")


def test_a_mat_variable_is_loaded_only_when_asked_for_and_after_its_memory_check(tmp_path, monkeypatch):
    """A v5 file may hold compressed variables that decode to gigabytes (a tester's file took 5.7 GB to read
    beside its signals): each variable is loaded alone, when asked for, after checking its declared size."""
    path = tmp_path / "r.mat"
    t = np.arange(2000) / 1000.0
    scipy.io.savemat(path, {"time": t, "piston": 1e-3 * np.sin(t), "bomb": np.zeros(3_000_000),
                            "z": np.ones(10) * (1 + 1j), "label": "run 7"}, do_compression=True)
    loaded = []
    real = scipy.io.loadmat
    monkeypatch.setattr(scipy.io, "loadmat", lambda *a, **k: loaded.append(k["variable_names"]) or real(*a, **k))
    rec = read_recording(path)
    assert sorted(rec.names()) == ["bomb", "piston", "time", "z"] and "label" in rec.skipped
    assert rec.get("piston", "piston", "position").size == 2000
    assert loaded == [["piston"]], "nothing else decoded"
    with pytest.raises(ConfigError, match="'z' cannot be the mold: complex numbers; a signal is real"):
        rec.get("z", "mold")
    _small_memory(monkeypatch, 1e6)
    with pytest.raises(ConfigError, match=r"column 'bomb' \(3000000 samples\) needs 0.024 GB, more than the 0.001"):
        rec.get("bomb", "mold")


def test_an_hdf5_dataset_stored_in_other_files_is_not_read(tmp_path):
    """External storage and virtual datasets name other files: reading them opened a FIFO named there and
    hung. They are not columns of this file."""
    import os

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    t = np.arange(2000) / 1000.0
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        f["time"] = t
        f["mold"] = 1e-3 * np.sin(2 * np.pi * 4 * t)
        f.create_dataset("piston", shape=(2000,), dtype="<f8", external=[(str(fifo), 0, 16000)])
        layout = h5py.VirtualLayout(shape=(2000,), dtype="f8")
        layout[:] = h5py.VirtualSource(str(tmp_path / "elsewhere.h5"), "x", shape=(2000,))
        f.create_virtual_dataset("velocity", layout)
    rec = read_recording(path)
    assert rec.names() == ["mold", "time"]
    with pytest.raises(ConfigError, match="'piston' cannot be the piston: its data lie in other files"):
        rec.get("piston", "piston", "position")
    assert "velocity" in rec.skipped
