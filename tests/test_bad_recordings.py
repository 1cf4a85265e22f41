"""`moldosc diagnose` on bad input: every case is one line on stderr naming the
file (and the line, column or variable), what is wrong and what is allowed;
exit status 2; no traceback; nothing written."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

from moldosc.cli import main

RATE = 1000.0
T = np.arange(0, 3, 1 / RATE)
PISTON = 3e-3 * np.sin(2 * np.pi * 4.6 * T) + 3e-5 * np.sin(2 * np.pi * 9.2 * T)
MOLD = -1.33 * PISTON

#: (id, build(tmp_path) -> (recording, extra arguments), fragments the one line must hold)
Case = tuple[str, Callable[[Path], tuple[Path, list[str]]], tuple[str, ...]]
CASES: list[Case] = []


def case(*fragments: str):
    def register(build):
        CASES.append((build.__name__, build, fragments))
        return build
    return register


def rows(t=T, piston=PISTON, mold=MOLD) -> list[str]:
    return [f"{float(a)!r},{float(b)!r},{float(c)!r}" for a, b, c in zip(t, piston, mold)]


def csv(tmp: Path, lines: list[str], header: str = "time,piston,mold", name: str = "rec.csv") -> Path:
    path = tmp / name
    path.write_text("\n".join([header, *lines]) + "\n", encoding="utf-8")
    return path


def replaced(lines: list[str], i: int, text: str) -> list[str]:
    lines = list(lines)
    lines[i] = text
    return lines


# --- not a CSV at all ------------------------------------------------------------------------------------------

@case("rec.csv: not a text file", "not UTF-8")
def binary_garbage(tmp):
    (tmp / "rec.csv").write_bytes(bytes(range(256)) * 4)
    return tmp / "rec.csv", []


@case("rec.csv: not a text file", "NUL byte")
def nul_bytes(tmp):
    (tmp / "rec.csv").write_bytes(b"time,piston,mold\n0,\x00,1\n")
    return tmp / "rec.csv", []


@case("rec.csv: empty file")
def empty_csv(tmp):
    (tmp / "rec.csv").write_bytes(b"")
    return tmp / "rec.csv", []


@case("rec.csv: empty; a CSV recording has a header row")
def only_comments(tmp):
    return csv(tmp, ["# nothing", ""], header="# a comment"), []


@case("rec.csv: 0 rows of data after the header", "at least 2")
def header_only(tmp):
    return csv(tmp, []), []


@case("rec.csv: 1 row of data after the header")
def one_row(tmp):
    return csv(tmp, rows()[:1]), []


@case("rec.csv, line 6: 2 cells, but the header (line 1) names 3 columns")
def short_row(tmp):
    return csv(tmp, replaced(rows(), 4, "0.004,1e-3")), []


@case("rec.csv, line 6: 4 cells", "names 3 columns")
def long_row(tmp):
    return csv(tmp, replaced(rows(), 4, "0.004,1e-3,2e-3,7")), []


@case("rec.csv, line 6, column 'piston': 'abc' is not a number", "empty cell or NaN for a missing sample")
def non_numeric_cell(tmp):
    return csv(tmp, replaced(rows(), 4, "0.004,abc,1e-3")), []


@case("rec.csv, line 2, column 'time': '0,0' is not a number", "(decimal commas? use a point as decimal separator)")
def decimal_commas(tmp):
    return csv(tmp, [r.replace(",", ";").replace(".", ",") for r in rows()], header="time;piston;mold"), []


@case("rec.csv, line 2, column 'time': '0,0' is not a number", "(decimal commas? use a point as decimal separator)")
def quoted_decimal_commas(tmp):
    return csv(tmp, [",".join(f'"{c}"' for c in r.replace(".", ";").split(",")).replace(";", ",")
                     for r in rows()]), []


@case("rec.csv, line 2: 4 cells, but the header (line 1) names 3 columns (decimal commas? use a point as decimal "
      "separator)")
def decimal_commas_under_a_comma_header(tmp):
    return csv(tmp, ["0,5;1,5;2,5"] * 3000), []


@case("rec.csv, line 2: 4 cells, but the header (line 1) names 2 columns (decimal commas?")
def decimal_commas_split_at_the_comma(tmp):
    return csv(tmp, ["0,5,1,5"] * 3000, header="time,piston"), []


@case("rec.csv, line 1: columns 2 and 3 are both named 'piston'", "unique")
def duplicate_names(tmp):
    return csv(tmp, rows(), header="time,piston,piston"), []


@case("both named 'piston'")
def duplicate_names_with_units(tmp):
    return csv(tmp, rows(), header="time [s],piston [mm],piston [m]"), []


@case("rec.csv, line 1: column 2 of the header has no name")
def unnamed_column(tmp):
    return csv(tmp, rows(), header="time,,mold"), []


@case("rec.csv, line 2: numbers where the header should be", "a line starting with # is a comment")
def no_header(tmp):
    return csv(tmp, rows(), header="# time,piston,mold"), []


# --- cells that are not measurements ---------------------------------------------------------------------------

@case("rec.csv: column 'mold', line 6: inf is not a measurement", "finite numbers")
def infinite_cell(tmp):
    return csv(tmp, replaced(rows(), 4, "0.004,1e-3,inf")), []


@case("rec.csv: column 'piston', line 6: inf is not a measurement")
def overflowing_cell(tmp):
    return csv(tmp, replaced(rows(), 4, "0.004,1e400,0")), []


@case("rec.csv: column 'piston', line 6: 1e+302 m is not a position of a mold oscillator", "≤ 1 m")
def value_near_float_max(tmp):
    return csv(tmp, replaced(rows(), 4, "0.004,1e302,1e302")), []


@case("rec.csv: column 'piston', line 2: ", "is the unit right?")
def millimetres_without_a_unit(tmp):
    return csv(tmp, rows(T, 1e3 * PISTON + 5, 1e3 * MOLD)), []


@case("rec.csv: column 'mold' has unit [furlong]")
def unknown_unit(tmp):
    return csv(tmp, rows(), header="time [s],piston [m],mold [furlong]"), []


@case("rec.csv: column 'mold', line ", "is not an acceleration of a mold oscillator", "1000 m/s²")
def implausible_acceleration(tmp):
    return csv(tmp, rows(T, PISTON, 1e7 * MOLD), header="time,piston,mold [m/s^2]"), []


# --- the time column ---------------------------------------------------------------------------------------------

@case("rec.csv: column 'time', line 12: time is missing", "every sample needs its time")
def missing_time(tmp):
    return csv(tmp, replaced(rows(), 10, ",1e-3,1e-3")), []


@case("rec.csv: column 'time', line 502: t = 0.499 s does not come after 0.499 s (line 501)", "strictly")
def repeated_time(tmp):
    t = T.copy()
    t[500] = t[499]
    return csv(tmp, rows(t)), []


@case("rec.csv: column 'time', line 3", "does not come after")
def decreasing_time(tmp):
    return csv(tmp, rows(T[::-1])), []


@case("rec.csv: column 'time', line", "sample periods off a uniform grid (the median step: ", "allowed: 0.25")
def jittery_time(tmp):
    t = T + np.random.default_rng(2).uniform(-0.4, 0.4, T.size) / RATE
    return csv(tmp, rows(t)), []


@case("rec.csv: column 'time', line 1002: a gap of 7.001 s (7001 sample periods) after line 1001", "allowed: 50 %")
def huge_gap(tmp):
    t = T.copy()
    t[1000:] += 7.0
    return csv(tmp, rows(t)), []


@case("rec.csv: column 'time', line 3002: a gap of 1e+302 s (1e+305 sample periods)")
def time_near_float_max(tmp):
    return csv(tmp, [*rows(), "1e302,0,0"]), []


@case("rec.csv: column 'time' has no unit and steps by 1 (the median step): as seconds that is 1 Hz sampling",
      "`time [ms]`")
def millisecond_ticks_without_a_unit(tmp):
    return csv(tmp, rows(np.rint(1e3 * T))), []


@case("rec.h5: column 'time' has no unit and steps by 1000 (the median step)", "an HDF5 `unit` attribute")
def microsecond_ticks_without_a_unit_h5(tmp):
    return h5(tmp, {"time": np.rint(1e6 * T), "piston": PISTON, "mold": MOLD}), []


@case("rec.csv: column 'time' has no unit and steps by 0.5 (the median step): as seconds that is 2 Hz sampling",
      "a sample index, or clock ticks in ms or us?")
def half_millisecond_ticks_without_a_unit(tmp):
    # A tester's 2 kHz record in ms (steps of 0.5) was read as 2 Hz: f₀ = 0.0046 Hz, with a whole diagnosis.
    return csv(tmp, rows(0.5 * np.arange(T.size))), []


@case("rec.csv: column 'time' has no unit and steps by 1 (the median step)", "a sample index")
def a_sample_index_as_time(tmp):
    return csv(tmp, rows(np.arange(T.size, dtype=float))), []


@case("rec.csv: column 'time': a median step of 0.001 us is 1e+09 Hz sampling", "allowed: 1 to 1e+07 Hz",
      "is the time unit right?")
def time_unit_far_too_fine(tmp):
    return csv(tmp, rows(T), header="time [us],piston,mold"), []


# --- what the analysis needs -------------------------------------------------------------------------------------

@case("rec.csv: the record (0–0.5 s) holds 2.30 periods of", "at least 8 whole periods are needed")
def too_short_for_whole_periods(tmp):
    return csv(tmp, rows()[:500]), []


@case("rec.csv: mold: 0 usable samples", "no usable signal")
def mold_all_missing(tmp):
    return csv(tmp, rows(T, PISTON, np.full(T.size, np.nan))), []


@case("rec.csv: mold: 60.1 % of the samples in the part analysed are missing", "at most 50 %")
def mold_mostly_missing(tmp):
    mold = MOLD.copy()
    mold[np.random.default_rng(3).random(T.size) < 0.6] = np.nan
    return csv(tmp, rows(T, PISTON, mold)), []


@case("rec.csv: piston: constant (0.002)", "no usable signal")
def constant_piston(tmp):
    return csv(tmp, rows(T, np.full(T.size, 2e-3))), []


@case("rec.csv: no time column (time or t); give the sample rate", "--rate")
def no_time_and_no_rate(tmp):
    return csv(tmp, [f"{float(p)!r},{float(m)!r}" for p, m in zip(PISTON, MOLD)], header="piston,mold"), []


@case("--rate: sample_rate = 2000 Hz", "has a time column")
def rate_with_a_time_column(tmp):
    return csv(tmp, rows()), ["--rate", "2000"]


@case("rec.csv: no column 'x_piston' for the piston position; available: time, piston, mold")
def missing_column(tmp):
    return csv(tmp, rows()), ["--piston", "x_piston"]


@case("rec.csv: piston: its strongest line, 4.6 Hz, lies above 80 % of the Nyquist frequency (5 Hz)",
      "record at least 11.5 Hz")
def sampled_too_slowly(tmp):
    t = np.arange(0, 10, 0.1)  # 10 Hz, in seconds as it says (without a unit, that slow a clock is asked about)
    return csv(tmp, rows(t, 3e-3 * np.sin(2 * np.pi * 4.6 * t), -3e-3 * np.sin(2 * np.pi * 4.6 * t)),
               header="time [s],piston,mold"), []


@case("rec.csv: the harmonics keep changing until", "give start (and end)")
def never_settles(tmp):
    t = np.arange(0, 6, 1 / RATE)
    grow = 1 + 3 * t / t[-1]
    p = 1e-3 * grow * np.sin(2 * np.pi * 4.6 * t)
    return csv(tmp, rows(t, p, -1.33 * p)), []


@case("--start: start = 25 s: outside the recording (the recording spans 0–3 s)", "allowed: 0 ≤ start < 3")
def start_after_the_end(tmp):
    return csv(tmp, rows()), ["--start", "25"]


@case("--end: end = -1 s: outside the recording")
def end_before_the_start(tmp):
    return csv(tmp, rows()), ["--end", "-1"]


@case("--end: end = 1 s: must come after the start (2 s)")
def end_before_start(tmp):
    return csv(tmp, rows()), ["--start", "2", "--end", "1"]


@case("rec.csv: the part analysed (2–3 s) holds 4.60 periods")
def span_too_short(tmp):
    return csv(tmp, rows()), ["--start", "2"]


# --- the file itself ---------------------------------------------------------------------------------------------

@case("rec.csv: cannot read: a directory, not a file")
def a_directory(tmp):
    (tmp / "rec.csv").mkdir()
    return tmp / "rec.csv", []


@case("rec.csv: cannot read: a special file (FIFO, device or socket)")
def a_fifo(tmp):
    os.mkfifo(tmp / "rec.csv")
    return tmp / "rec.csv", []


@case("rec.csv: cannot read: no such file")
def no_file(tmp):
    return tmp / "rec.csv", []


@case("rec.xlsx: unknown recording type '.xlsx'; use .csv, .mat, .h5 or .hdf5")
def unknown_type(tmp):
    (tmp / "rec.xlsx").write_bytes(b"PK\x03\x04")
    return tmp / "rec.xlsx", []


# --- MATLAB ------------------------------------------------------------------------------------------------------

def mat(tmp: Path, variables: dict) -> Path:
    scipy.io.savemat(tmp / "rec.mat", variables)
    return tmp / "rec.mat"


@case("rec.mat: not a readable MATLAB file")
def text_named_mat(tmp):
    (tmp / "rec.mat").write_text("time,piston,mold\n0,1,2\n")
    return tmp / "rec.mat", []


@case("rec.mat: empty file (0 bytes)")
def empty_mat(tmp):
    (tmp / "rec.mat").write_bytes(b"")
    return tmp / "rec.mat", []


@case("rec.mat: not a readable MATLAB file")
def truncated_mat(tmp):
    data = mat(tmp, {"piston": PISTON, "mold": MOLD}).read_bytes()
    (tmp / "rec.mat").write_bytes(data[: len(data) // 2])
    return tmp / "rec.mat", ["--rate", "1000"]


@case("rec.mat: 'piston' cannot be the piston position: complex numbers; a signal is real")
def complex_variable(tmp):
    return mat(tmp, {"piston": PISTON * (1 + 1j), "mold": MOLD}), ["--rate", "1000"]


@case("rec.mat: 'mold' cannot be the mold position: a 3000×2 array; a signal is a vector")
def matrix_variable(tmp):
    return mat(tmp, {"piston": PISTON, "mold": np.column_stack([MOLD, MOLD])}), ["--rate", "1000"]


@case("rec.mat: 'piston' cannot be the piston position: a MATLAB char, not numbers")
def text_variable(tmp):
    return mat(tmp, {"piston": "three millimetres", "mold": MOLD}), ["--rate", "1000"]


@case("rec.mat: column 'mold' has 2900 samples but 'piston' has 3000", "one sample each per time step")
def unequal_variables(tmp):
    return mat(tmp, {"piston": PISTON, "mold": MOLD[:2900]}), ["--rate", "1000"]


@case("rec.mat: the time column 'time' has 2000 samples but the signals have 3000")
def short_time_variable(tmp):
    return mat(tmp, {"time": T[:2000], "piston": PISTON, "mold": MOLD}), []


# The piston's type shows when it is read (a variable is decoded only when asked for).
@case("rec.mat: 'piston' cannot be the piston position: complex numbers; a signal is real")
def nothing_usable(tmp):
    return mat(tmp, {"piston": PISTON * 1j, "mold": 3.0}), ["--rate", "1000"]


# --- HDF5 --------------------------------------------------------------------------------------------------------

def h5(tmp: Path, datasets: dict, name: str = "rec.h5") -> Path:
    with h5py.File(tmp / name, "w") as f:
        for key, value in datasets.items():
            f[key] = value
    return tmp / name


@case("rec.h5: not a readable HDF5 file", "truncated")
def truncated_h5(tmp):
    data = h5(tmp, {"time": T, "piston": PISTON, "mold": MOLD}).read_bytes()
    (tmp / "rec.h5").write_bytes(data[: len(data) // 2])
    return tmp / "rec.h5", []


@case("rec.h5: not a readable HDF5 file")
def random_bytes_h5(tmp):
    (tmp / "rec.h5").write_bytes(np.random.default_rng(5).bytes(4096))
    return tmp / "rec.h5", []


@case("rec.h5: column 'time', sample 6: inf is not a measurement")
def infinite_time_h5(tmp):
    t = T.copy()
    t[5] = np.inf
    return h5(tmp, {"time": t, "piston": PISTON, "mold": MOLD}), []


@case("rec.h5: 'piston' could be any of 'a/piston', 'b/piston': give the full name")
def ambiguous_names(tmp):
    return h5(tmp, {"time": T, "a/piston": PISTON, "b/piston": PISTON, "mold": MOLD}), []


@case("rec.h5: column 'mold' has 1500 samples but 'piston' has 3000")
def unequal_datasets(tmp):
    return h5(tmp, {"time": T, "piston": PISTON, "mold": MOLD[::2]}), []


@case("rec.h5: 'mold' cannot be the mold position: a 2×3000 array")
def matrix_dataset(tmp):
    return h5(tmp, {"time": T, "piston": PISTON, "mold": np.vstack([MOLD, MOLD])}), []


def mat73(tmp: Path, variables: dict[str, tuple[object, dict]]) -> Path:
    """A MATLAB v7.3 MAT-file as MATLAB writes it: HDF5 after a 512-byte header, each variable with its
    MATLAB_class (and MATLAB_empty) attribute; ``variables``: name → (data, attributes)."""
    path = tmp / "rec.mat"
    with h5py.File(path, "w", userblock_size=512) as f:
        for name, (data, attrs) in variables.items():
            if isinstance(data, dict):
                group = f.create_group(name)
                for field, value in data.items():
                    group[field] = value
                    group[field].attrs["MATLAB_class"] = np.bytes_(b"double")
                target = group
            else:
                f[name] = data
                target = f[name]
            for key, value in attrs.items():
                target.attrs[key] = value
        refs = f.create_group("#refs#")
        refs["a"] = PISTON  # a cell's contents: MATLAB's storage, not a variable
        refs["a"].attrs["MATLAB_class"] = np.bytes_(b"double")
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
    with path.open("r+b") as out:
        out.write(header.ljust(116) + b"\0" * 8 + b"\x00\x02" + b"IM")
    return path


def double(values) -> tuple[object, dict]:
    return values, {"MATLAB_class": np.bytes_(b"double")}


@case("rec.mat: 'piston' cannot be the piston position: a MATLAB char, not numbers")
def char_variable_v73(tmp):
    text = np.frombuffer("three millimetres, more or less".encode("utf-16-le"), np.uint16).reshape(-1, 1)
    return mat73(tmp, {"piston": (text, {"MATLAB_class": np.bytes_(b"char")}), "mold": double(MOLD)}), \
        ["--rate", "1000"]


@case("rec.mat: 'piston' cannot be the piston position: empty (MATLAB_empty)")
def empty_variable_v73(tmp):
    # MATLAB stores an empty array as its dimensions, [0 0]: two numbers that are not samples.
    return mat73(tmp, {"piston": (np.array([0, 0], np.uint64), {"MATLAB_class": np.bytes_(b"double"),
                                                                 "MATLAB_empty": np.uint8(1)}),
                       "mold": double(MOLD)}), ["--rate", "1000"]


@case("rec.mat: 'mold' cannot be the mold position: true/false values, not numbers")
def logical_variable_v73(tmp):
    return mat73(tmp, {"piston": double(PISTON),
                       "mold": ((MOLD > 0).astype(np.uint8), {"MATLAB_class": np.bytes_(b"logical")})}), \
        ["--rate", "1000"]


@case("rec.mat: no numeric columns found", "piston: a MATLAB char, not numbers", "s: a MATLAB struct, not numbers",
      "c: a MATLAB cell, not numbers", "e: empty (MATLAB_empty)")
def nothing_numeric_v73(tmp):
    text = np.frombuffer("abc".encode("utf-16-le"), np.uint16).reshape(-1, 1)
    return mat73(tmp, {"piston": (text, {"MATLAB_class": np.bytes_(b"char")}),
                       "s": ({"piston": PISTON, "mold": MOLD}, {"MATLAB_class": np.bytes_(b"struct")}),
                       "c": (np.array([1, 2], np.uint64), {"MATLAB_class": np.bytes_(b"cell")}),
                       "e": (np.array([0, 0], np.uint64), {"MATLAB_class": np.bytes_(b"double"),
                                                           "MATLAB_empty": np.uint8(1)})}), ["--rate", "1000"]


@case("rec.h5: 'piston' cannot be the piston position: an external link (to '/piston' in 'other.h5')",
      "only the file given is read")
def external_link_asked_for(tmp):
    path = h5(tmp, {"time": T, "mold": MOLD})
    with h5py.File(path, "a") as f:
        f["piston"] = h5py.ExternalLink("other.h5", "/piston")
    return path, []


@case("rec.h5: no time column (time or t); 'time' is an external link (to '/t' in 'other.h5')",
      "give the sample rate")
def time_as_an_external_link(tmp):
    path = h5(tmp, {"piston": PISTON, "mold": MOLD})
    with h5py.File(path, "a") as f:
        f["time"] = h5py.ExternalLink("other.h5", "/t")
    return path, []


@case("rec.h5: no numeric columns found", "piston: an external link (to '/piston' in 'other.h5')")
def only_external_links(tmp):
    path = tmp / "rec.h5"
    with h5py.File(path, "w") as f:
        f["piston"] = h5py.ExternalLink("other.h5", "/piston")
    return path, []


# --- the model's configuration (diagnose --preset --config) -------------------------------------------------------

def config(tmp: Path, content: bytes) -> tuple[Path, list[str]]:
    (tmp / "plant.toml").write_bytes(content)
    return csv(tmp, rows()), ["--preset", "nucor-testbed", "--config", str(tmp / "plant.toml")]


@case("--config: config_file = ", "plant.toml': not UTF-8 text (byte 0)")
def binary_config(tmp):
    return config(tmp, bytes(range(255, 0, -1)))


@case("plant.toml: not valid TOML")
def garbage_config(tmp):
    return config(tmp, "ünïcödé = = [\n".encode())


@case("plant.toml: not valid TOML (line 3, column 13: a string opened here is never closed)")
def unterminated_string_config(tmp):
    return config(tmp, b'base = "nucor-testbed"\n[beam]\nmold_mass = "2.4 t\n\n[servo]\n')


@case("rec.csv, line 6, column 'piston': 'abc' is not a number")
def config_with_a_byte_order_mark(tmp):
    # The configuration is read (a BOM is no TOML error): the recording's error comes next.
    _, args = config(tmp, b'\xef\xbb\xbfbase = "nucor-testbed"\n[beam]\nmold_mass = "2.4 t"\n')
    return csv(tmp, replaced(rows(), 4, "0.004,abc,1e-3")), args


@case("plant.toml: arrays or tables nested too deeply")
def deeply_nested_config(tmp):
    return config(tmp, b"x = " + b"[" * 5000 + b"]" * 5000)


@case("plant.toml: beam.mold_mass = inf: expected a finite value in kg")
def infinite_mass(tmp):
    return config(tmp, b'base = "nucor-testbed"\n[beam]\nmold_mass = inf\n')


@case("plant.toml: operation.imc_frequencies.0 = inf: expected a finite value in Hz")
def infinite_filter(tmp):
    return config(tmp, b'base = "nucor-testbed"\n[operation]\nimc_frequencies = [inf]\n')


@case("beam.mold_mass = 9999999999", "…: too large a number in kg")
def enormous_integer(tmp):
    return config(tmp, b'base = "nucor-testbed"\n[beam]\nmold_mass = ' + b"9" * 400 + b"\n")


@case("plant.toml: an integer of more than 4300 digits")
def integer_beyond_python(tmp):
    return config(tmp, b'base = "nucor-testbed"\n[beam]\nmold_mass = ' + b"9" * 5000 + b"\n")


@case("--config: config_file = ", "cannot read: a special file")
def fifo_config(tmp):
    path, args = config(tmp, b"")
    (tmp / "plant.toml").unlink()
    os.mkfifo(tmp / "plant.toml")
    return path, args


@pytest.mark.parametrize("build, fragments", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_bad_input_is_one_line_naming_it(tmp_path, capsys, build, fragments):
    recording, args = build(tmp_path)
    out = tmp_path / "figures"
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["diagnose", str(recording), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("moldosc diagnose: error: "), err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "something was written"


BAD_ARGUMENTS = [
    (["--orders", "0"], "--orders: 0: must be a whole number from 1 to 50"),
    (["--orders", "x"], "--orders: 'x' is not a whole number"),
    (["--orders", "51"], "from 1 to 50"),
    (["--start", "nan"], "--start: 'nan': must be a finite number of seconds"),
    (["--end", "inf"], "--end: 'inf': must be a finite number of seconds"),
    (["--rate", "-5"], "--rate: '-5': must be a finite number > 0"),
]


@pytest.mark.parametrize("args, fragment", BAD_ARGUMENTS, ids=[" ".join(a) for a, _ in BAD_ARGUMENTS])
def test_a_bad_flag_is_refused_before_reading(tmp_path, capsys, args, fragment):
    with pytest.raises(SystemExit) as exit_:
        main(["diagnose", str(tmp_path / "rec.csv"), *args])
    assert exit_.value.code == 2
    first, *rest = capsys.readouterr().err.strip().splitlines()
    assert fragment in first and len(rest) <= 1 and all("--help" in line for line in rest), first


def test_what_the_rules_allow_is_read(tmp_path, capsys):
    """The other side of the rules: a BOM, `;` separators, comments, NaN cells, a trailing empty line,
    gaps of whole samples and a little timing jitter are fine, and the gap is counted as missing."""
    t = T + np.random.default_rng(4).uniform(-0.2, 0.2, T.size) / RATE
    keep = np.ones(T.size, bool)
    keep[1200:1300] = False
    lines = [r.replace(",", ";") for r, k in zip(rows(t), keep) if k]
    lines[7] = lines[7].split(";")[0] + ";NaN;"
    text = "# exported by a logger\ntime [s];piston [m];mold [m]\n" + "\n".join(lines) + "\n\n"
    path = tmp_path / "rec.csv"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert main(["diagnose", str(path), "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["gap_samples"] == 100 and result["missing_fraction"] > 0.03
    assert result["fundamental_hz"] == pytest.approx(4.6, abs=1e-3)


@pytest.mark.parametrize("unit, factor", [("ms", 1e3), ("us", 1e6), ("µs", 1e6), ("μs", 1e6), ("s", 1.0)])
def test_a_time_unit_scales_the_frequencies(tmp_path, capsys, unit, factor):
    """Clock ticks with their unit are read in it (`us` and `µs` as `um` and `µm` are); the fundamental is
    the recording's, not 1000× off."""
    path = csv(tmp_path, rows(np.rint(factor * T * 1e3) / 1e3), header=f"time [{unit}],piston,mold")
    assert main(["diagnose", str(path), "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["fundamental_hz"] == pytest.approx(4.6, abs=1e-3)


def test_a_v73_mat_file_reads_its_numeric_variables(tmp_path, capsys):
    """The other side: double and single variables of a v7.3 file (MATLAB's N×1 columns) are signals, beside
    text, a struct and MATLAB's #refs# storage, which are not."""
    text = np.frombuffer("a note".encode("utf-16-le"), np.uint16).reshape(-1, 1)
    path = mat73(tmp_path, {"time": double(T.reshape(1, -1)), "piston": double(PISTON.reshape(1, -1)),
                            "mold": (MOLD.astype(np.float32).reshape(1, -1), {"MATLAB_class": np.bytes_(b"single")}),
                            "note": (text, {"MATLAB_class": np.bytes_(b"char")})})
    assert main(["diagnose", str(path), "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["fundamental_hz"] == pytest.approx(4.6, abs=1e-3)
