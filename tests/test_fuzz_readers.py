"""Generated input for the recording reader (CSV, MAT, HDF5), `diagnose` and
the configuration loader: each either gives a valid result or the project's
one-line error, never another exception, and writes nothing.

The default Hypothesis profile tries 60 derandomized examples per target;
``MOLDOSC_HYPOTHESIS_PROFILE=fuzz`` (or ``--hypothesis-profile fuzz``) 5000.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from moldosc.analysis.diagnosis import diagnose_signals
from moldosc.cli import main
from moldosc.config import PlantConfig, load_plant
from moldosc.errors import ConfigError, MoldoscError
from moldosc.recordings import Recording, read_recording

pytestmark = pytest.mark.fuzz


def one_line(exc: Exception) -> None:
    """The project's error: a MoldoscError whose message is one non-empty line."""
    assert isinstance(exc, MoldoscError), repr(exc)
    text = str(exc)
    assert text.strip() and len(text.splitlines()) == 1, repr(text)


@contextlib.contextmanager
def folder():
    """A fresh folder per example; on the way out, nothing in it but what the example put there."""
    with tempfile.TemporaryDirectory() as name:
        path = Path(name)
        yield path


def listing(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


def check_recording(rec: Recording) -> None:
    """What a Recording promises: named 1-D float columns of ≥ 2 samples; every column either comes out
    of ``get`` in SI with finite or missing values, or is refused in one line."""
    assert rec.columns
    for name in rec.columns:
        try:
            # A column is decoded when asked for (MAT, HDF5): what it turns out to be is refused in one line.
            values = rec.columns[name]
        except ConfigError as exc:
            one_line(exc)
            continue
        assert isinstance(name, str) and values.ndim == 1 and values.dtype == np.float64 and values.size >= 2
        try:
            si = rec.get(name, "test", "position")
        except ConfigError as exc:
            one_line(exc)
            continue
        assert not np.isinf(si).any() and np.all(np.isnan(si) | (np.abs(si) <= 1.0))


def read_or_refuse(path: Path) -> None:
    try:
        rec = read_recording(path)
    except ConfigError as exc:
        one_line(exc)
        return
    check_recording(rec)


def run_diagnose(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def diagnose_or_refuse(path: Path, *args: str) -> None:
    """The whole command: exit 0 or 1 with a strict-JSON result, or 2 with one line on stderr."""
    before = listing(path.parent)
    code, out, err = run_diagnose(["diagnose", str(path), "--json", *args])
    assert listing(path.parent) == before, "diagnose wrote something"
    assert "Traceback" not in err
    if code == 2:
        assert len(err.splitlines()) == 1 and err.startswith("moldosc diagnose: error: "), err
        return
    assert code in (0, 1), (code, err)
    result = json.loads(out, parse_constant=lambda name: pytest.fail(f"{name} in the JSON"))
    assert result["periodic"] is (code == 0)


# --- CSV -------------------------------------------------------------------------------------------------------

@given(st.binary(max_size=3000))
def test_csv_bytes(data):
    with folder() as tmp:
        (tmp / "rec.csv").write_bytes(data)
        read_or_refuse(tmp / "rec.csv")
        assert listing(tmp) == ["rec.csv"]


NAMES = ["time", "t", "time [s]", "time [ms]", "piston", "piston [mm]", "PISTON", "mold", "mold [mm]",
         "mold [m/s^2]", "mold [g]", "reference", "x [furlong]", "", " ", "a;b", '"q"', "#c", "piston [m]"]
CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e-2, 1e-2).map(repr),
    st.integers(-10**30, 10**30).map(str),
    st.sampled_from(["", " ", "nan", "NaN", "inf", "-inf", "1e400", "-1e308", "1e302", "abc", "1,5", "0x10",
                     "1_000", "١٢", "--1", '"3"', "#", "\t"]),
)


@given(st.data())
def test_csv_tables(data):
    header = data.draw(st.lists(st.sampled_from(NAMES), min_size=1, max_size=5), label="header")
    delimiter = data.draw(st.sampled_from([",", ";", "\t"]), label="delimiter")
    width = st.integers(len(header) - 1, len(header) + 1) if data.draw(st.booleans()) else st.just(len(header))
    rows = data.draw(st.lists(width.flatmap(lambda n: st.lists(CELLS, min_size=max(n, 0), max_size=max(n, 0))),
                              max_size=60), label="rows")
    text = "\n".join(delimiter.join(r) for r in [header, *rows]) + data.draw(st.sampled_from(["", "\n", "\n\n"]))
    with folder() as tmp:
        path = tmp / "rec.csv"
        path.write_text(text, encoding=data.draw(st.sampled_from(["utf-8", "utf-8-sig"])))
        read_or_refuse(path)
        diagnose_or_refuse(path, *data.draw(st.sampled_from([[], ["--rate", "1000"], ["--piston", "mold"]])))


#: What a generated recording gets wrong, if anything (None: nothing, most of the time).
FAULTS = [None, None, None, None, None, "orders", "jitter", "gap", "amplitude", "missing", "span", "short"]

#: The faults that must be refused whatever else was drawn.
REFUSED = ("orders", "jitter", "gap", "missing")


@given(st.data(), st.sampled_from(FAULTS), st.booleans(), st.integers(0, 2**16))
def test_diagnose_generated_signals(data, fault, acceleration, seed):
    """Structurally valid signals with every parameter the analysis depends on drawn (mostly in range,
    so that it runs to the end; one fault at a time out of range): a Diagnosis whose JSON is strict and
    whose claims are consistent, or one line."""
    draw = data.draw
    rate = draw(st.floats(5, 5000), label="rate")
    f = draw(st.floats(0.05, 400), label="f")
    seconds = draw(st.floats(0.5, 7.5).map(lambda p: p / f) if fault == "short" else st.floats(1.0, 8), label="s")
    n = min(int(rate * seconds), 6000)
    assume(n >= 20)
    amplitude = draw(st.floats(1.0, 1e300) if fault == "amplitude" else st.floats(1e-9, 0.5), label="amplitude")
    ratio = draw(st.floats(-2, 2) | st.floats(-50, 50), label="ratio")
    noise = draw(st.just(0.0) | st.floats(0, 1e-2), label="noise")
    missing = draw(st.just(0.0) | st.floats(0, 0.4), label="missing")
    jitter = 0.0 if fault == "jitter" else draw(st.just(0.0) | st.floats(0, 0.2), label="jitter")
    gap = draw(st.integers(2 * n, 10**7) if fault == "gap" else st.just(0) | st.integers(0, n // 2), label="gap")
    orders = draw(st.sampled_from([-1, 0, 51, 10**6]) if fault == "orders" else st.integers(1, 12), label="orders")
    span = n / rate
    start = draw(st.floats(-1e3, 1e3) if fault == "span" else st.none() | st.floats(0, 0.3 * span), label="start")
    end = draw(st.none() | st.floats(-1e3, 1e3) if fault == "span" else st.none() | st.floats(0.6 * span, span),
               label="end")
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate + jitter * rng.uniform(-1, 1, n) / rate
    if fault == "jitter":
        # Far enough off that the fitted grid cannot absorb it (one of ≥ 20 samples moves it ≤ 1/5 of that).
        t[n // 3] += draw(st.floats(0.4, 5), label="off the grid") / rate
    t[n // 2:] += gap / rate
    piston = amplitude * np.sin(2 * np.pi * f * t) + noise * rng.standard_normal(n)
    mold = ratio * piston + noise * rng.standard_normal(n)
    for x in (piston, mold):
        x[rng.random(n) < missing] = np.nan
    if fault == "missing":
        piston[rng.permutation(n)[: int(0.6 * n) + 1]] = np.nan
    try:
        d = diagnose_signals(t, piston, mold, mold_is_acceleration=acceleration, orders=orders, start=start,
                             end=end, source="gen")
    except ConfigError as exc:
        one_line(exc)
        return
    assert fault not in REFUSED, fault
    result = json.loads(json.dumps(d.to_dict(), allow_nan=False))
    # The whole periods lie in the part analysed (a sample within half a sample period of its ends belongs
    # to it, and a recorded time may be up to a quarter period off the grid).
    near = 0.75 / d.sample_rate_hz
    assert d.span_s[0] - near <= d.window_s[0] and d.window_s[1] <= d.span_s[1] + near
    assert all(k * d.fundamental_hz <= 0.4 * d.sample_rate_hz for k, _, _ in d.amplification[1:])
    if not d.periodic:
        assert not result["resonant_orders"] and not result["recommended_filter_hz"] and result["free_line"] is None
    for k in d.resonant_orders:
        assert d.significant("piston", k) and d.significant("mold", k)


# --- MATLAB ------------------------------------------------------------------------------------------------------

MAT_VALUES = st.one_of(
    hnp.arrays(st.sampled_from([np.float64, np.float32, np.int16, np.uint8, np.complex128]),
               hnp.array_shapes(min_dims=0, max_dims=2, max_side=80)),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=10),
    hnp.arrays(np.float64, st.integers(0, 300), elements=st.floats(allow_nan=True, allow_infinity=True)),
)


@given(st.dictionaries(st.sampled_from(["piston", "mold", "time", "t", "xp", "xm", "reference", "Mold"]),
                       MAT_VALUES, max_size=5), st.sampled_from([[], ["--rate", "500"]]))
def test_mat_files(variables, args):
    with folder() as tmp:
        path = tmp / "rec.mat"
        scipy.io.savemat(path, variables)
        read_or_refuse(path)
        diagnose_or_refuse(path, *args)


@given(st.binary(max_size=2000), st.booleans())
def test_mat_bytes(data, with_header):
    with folder() as tmp:
        path = tmp / "rec.mat"
        if with_header:  # a valid MATLAB 5 header, so the parser goes on into the bytes that follow
            scipy.io.savemat(path, {"piston": np.arange(4.0)})
            data = path.read_bytes()[:128] + data
        path.write_bytes(data)
        read_or_refuse(path)


# --- HDF5 --------------------------------------------------------------------------------------------------------

H5_VALUES = st.one_of(
    hnp.arrays(st.sampled_from([np.float64, np.int32, np.complex64, np.bool_]),
               hnp.array_shapes(min_dims=0, max_dims=3, max_side=60)),
    hnp.arrays(np.float64, st.integers(1, 300), elements=st.floats(allow_nan=True, allow_infinity=True)),
    st.text(max_size=10),
)
UNITS = st.none() | st.sampled_from(["m", "mm", "s", "m/s^2", "g", "Pa", "", "\n", "µm"]) | st.binary(max_size=4) \
    | st.integers()


@given(st.dictionaries(st.sampled_from(["time", "piston", "mold", "signals/piston", "signals/mold", "a/piston",
                                        "t", "reference", "x/y/z"]), st.tuples(H5_VALUES, UNITS), max_size=5))
def test_hdf5_files(datasets):
    with folder() as tmp:
        path = tmp / "rec.h5"
        with h5py.File(path, "w") as f:
            for key, (value, unit) in datasets.items():
                try:
                    ds = f.create_dataset(key, data=value)
                except (ValueError, TypeError):
                    continue  # a path that clashes with a dataset made before it
                if unit is not None:
                    with contextlib.suppress(ValueError, TypeError):  # h5py refuses some, e.g. NUL in text
                        ds.attrs["unit"] = unit
        read_or_refuse(path)
        diagnose_or_refuse(path)


@given(st.binary(max_size=500), st.integers(0, 10**6), st.booleans())
def test_hdf5_bytes(data, where, corrupt_a_valid_file):
    with folder() as tmp:
        path = tmp / "rec.h5"
        if corrupt_a_valid_file:
            with h5py.File(path, "w") as f:
                f["time"] = np.arange(200) / 100
                f["piston"] = np.sin(np.arange(200.0))
            valid = bytearray(path.read_bytes())
            at = where % len(valid)
            valid[at:at + len(data)] = data
            data = bytes(valid)
        path.write_bytes(data)
        read_or_refuse(path)


# --- the configuration loader ------------------------------------------------------------------------------------

def load_or_refuse(**kwargs) -> None:
    try:
        plant = load_plant(**kwargs)
    except ConfigError as exc:
        one_line(exc)
        return
    assert isinstance(plant, PlantConfig)
    numbers = [v for section in (plant.beam, plant.servo, plant.operation) for v in section.model_dump().values()
               if isinstance(v, float)]
    assert all(math.isfinite(v) for v in numbers)


@given(st.text(max_size=400))
def test_toml_text(text):
    with folder() as tmp:
        (tmp / "plant.toml").write_text(text, encoding="utf-8")
        load_or_refuse(config_file=tmp / "plant.toml")
        assert listing(tmp) == ["plant.toml"]


@given(st.binary(max_size=400))
def test_toml_bytes(data):
    with folder() as tmp:
        (tmp / "plant.toml").write_bytes(data)
        load_or_refuse(config_file=tmp / "plant.toml")


KEYS = {"beam": ["mold_mass", "youngs_modulus", "half_length", "inertia_factor", "nonsense"],
        "servo": ["supply_pressure", "spool_limit", "spool_dynamics", "initial_pressure"],
        "operation": ["reference_frequency", "gain", "imc_frequencies", "imc_zeta", "imc_phases", "controller",
                      "frequency_schedule", "match_resonance", "timing", "casting_speed"],
        "discretization": ["n", "model"], "solver": ["tol"]}
TOML_VALUES = st.recursive(
    st.one_of(st.integers(-10**40, 10**40).map(str), st.floats(allow_nan=True, allow_infinity=True).map(
        lambda v: {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))),
        st.sampled_from(['"2.4 t"', '"200 GPa"', '"3 m"', '"kg**kg"', '"1e400 kg"', '""', "true", "false",
                         "1979-05-27", '"fd"', '"spectral"', '"p"', '"imc"', '"modified"', "0", "-1", "1e-300"])),
    lambda inner: st.lists(inner, max_size=3).map(lambda xs: "[" + ", ".join(xs) + "]")
    | st.lists(inner, max_size=2).map(lambda xs: "{" + ", ".join(f"k{i} = {x}" for i, x in enumerate(xs)) + "}"),
    max_leaves=6)


@given(st.sampled_from(['base = "nucor-testbed"\n', 'base = "severstal"\n', "", 'base = 3\n', 'base = "none"\n']),
       st.lists(st.tuples(st.sampled_from(sorted(KEYS)), st.data()), max_size=4), st.data())
def test_toml_structured(base, sections, data):
    lines = [base]
    for section, section_data in sections:
        lines.append(f"[{section}]")
        for key in section_data.draw(st.lists(st.sampled_from(KEYS[section]), max_size=3, unique=True)):
            lines.append(f"{key} = {section_data.draw(TOML_VALUES)}")
    with folder() as tmp:
        (tmp / "plant.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
        preset = data.draw(st.sampled_from([None, "nucor-testbed"]))
        load_or_refuse(preset=preset, config_file=tmp / "plant.toml")


@given(st.lists(st.one_of(
    st.text(max_size=40),
    st.tuples(st.sampled_from([f"{s}.{k}" for s, keys in KEYS.items() for k in keys] + ["beam", "a.b.c", ""]),
              TOML_VALUES | st.text(max_size=12)).map(lambda kv: f"{kv[0]}={kv[1]}")), max_size=3))
def test_set_values(overrides):
    load_or_refuse(preset="nucor-testbed", overrides=overrides)
