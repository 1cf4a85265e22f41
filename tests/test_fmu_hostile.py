"""An importer that breaks FMI 2.0's rules, through ctypes on the FMU's own binary: a second free, a step
after the free, a pointer that is no FMU state, a null GUID, a step past the stop time, a step of 10⁹ s.
Each answers fmi2Error (3) with a logged message, never a crash: every scenario runs in a child process,
since before the fixes some killed the process (glibc's double-free abort, a segfault). Also the
configuration's ranges in the description and at fmi2SetReal, and the README's FMPy example."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402

from moldosc.cli import main  # noqa: E402
from moldosc.config import load_preset  # noqa: E402
from moldosc.friction_model import FrictionConfig  # noqa: E402
from moldosc.simulate import simulate  # noqa: E402
from test_fmu import _slave  # noqa: E402  (tests/ is on the path: pytest's default import mode)

README = Path(__file__).resolve().parents[1] / "README.md"

# The child: loads the binary with ctypes, a logger through FMPy's proxy (the FMU's logger is variadic),
# runs one scenario and prints the statuses it got and the messages logged.
CHILD = r"""
import ctypes, json, sys
from ctypes import byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p, POINTER
from pathlib import Path
from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy

unzipped, guid, scenario = sys.argv[1:4]
lib = ctypes.CDLL(str(Path(unzipped) / "binaries" / "linux64" / "moldosc_plant.so"))
signatures = {
    "fmi2Instantiate": ([c_char_p, c_int, c_char_p, c_char_p, c_void_p, c_int, c_int], c_void_p),
    "fmi2FreeInstance": ([c_void_p], None),
    "fmi2SetupExperiment": ([c_void_p, c_int, c_double, c_double, c_int, c_double], c_int),
    "fmi2EnterInitializationMode": ([c_void_p], c_int),
    "fmi2ExitInitializationMode": ([c_void_p], c_int),
    "fmi2DoStep": ([c_void_p, c_double, c_double, c_int], c_int),
    "fmi2GetReal": ([c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)], c_int),
    "fmi2GetFMUstate": ([c_void_p, POINTER(c_void_p)], c_int),
    "fmi2SetFMUstate": ([c_void_p, c_void_p], c_int),
    "fmi2FreeFMUstate": ([c_void_p, POINTER(c_void_p)], c_int),
}
for name, (args, result) in signatures.items():
    getattr(lib, name).argtypes, getattr(lib, name).restype = args, result
log = []
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message: log.append(message.decode()))
addLoggerProxy(byref(callbacks))
location = Path(unzipped, "resources").as_uri().encode()

def instantiate(g=guid):
    return lib.fmi2Instantiate(b"hostile", 1, None if g is None else g.encode(), location, byref(callbacks), 0, 0)

def running(stop=None):
    c = instantiate()
    assert lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, int(stop is not None), stop or 0.0) == 0
    assert lib.fmi2EnterInitializationMode(c) == 0 and lib.fmi2ExitInitializationMode(c) == 0
    return c

statuses = []
if scenario == "free-twice":
    c = running()
    lib.fmi2FreeInstance(c)
    lib.fmi2FreeInstance(c)
    statuses.append(lib.fmi2DoStep(c, 0.0, 5e-4, 1))
elif scenario == "step-after-free":
    c = running()
    lib.fmi2FreeInstance(c)
    value = c_double()
    statuses += [lib.fmi2DoStep(c, 0.0, 5e-4, 1), lib.fmi2GetReal(c, byref(c_uint(10)), 1, byref(value))]
elif scenario == "garbage-state":
    c = running()
    garbage = c_void_p(0xDEADBEE0)
    statuses += [lib.fmi2SetFMUstate(c, garbage), lib.fmi2FreeFMUstate(c, byref(garbage)),
                 lib.fmi2GetFMUstate(c, byref(garbage))]
    state = c_void_p()
    assert lib.fmi2GetFMUstate(c, byref(state)) == 0
    freed = c_void_p(state.value)
    assert lib.fmi2FreeFMUstate(c, byref(state)) == 0
    statuses += [lib.fmi2SetFMUstate(c, freed), lib.fmi2FreeFMUstate(c, byref(freed))]
    lib.fmi2FreeInstance(c)
elif scenario == "null-guid":
    statuses.append(3 if instantiate(None) is None else 0)
elif scenario == "past-stop":
    c = running(stop=0.01)
    statuses.append(lib.fmi2DoStep(c, 0.0, 0.02, 1))
    assert lib.fmi2DoStep(c, 0.0, 0.01, 1) == 0  # up to the stop time is allowed
    lib.fmi2FreeInstance(c)
elif scenario == "huge-step":
    c = running()
    statuses.append(lib.fmi2DoStep(c, 0.0, 1e9, 1))
    lib.fmi2FreeInstance(c)
print(json.dumps({"statuses": statuses, "log": log}))
"""

SCENARIOS = {
    # scenario: (statuses expected, a phrase of the message logged, or None where no instance can log)
    "free-twice": ([3], None),
    "step-after-free": ([3, 3], None),
    "garbage-state": ([3] * 5, "is not a live FMU state of this FMU"),
    "null-guid": ([3], "fmuGUID is null"),
    "past-stop": ([3], "ends at 0.02 s, past the stop time 0.01 s"),
    "huge-step": ([3], "communication step 1e9 s: one fmi2DoStep spans at most 3600 s"),
}


@pytest.fixture(scope="module")
def testbed(tmp_path_factory):
    out = tmp_path_factory.mktemp("hostile")
    path = out / "testbed-p.fmu"
    assert main(["fmu", "export", "nucor-testbed", "--controller", "p", "--out", str(path)]) == 0
    return path, extract(str(path), str(out / "unzipped"))


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_a_hostile_importer_gets_fmi2error_not_a_crash(testbed, scenario):
    _, unzipped = testbed
    guid = read_model_description(unzipped).guid
    child = subprocess.run([sys.executable, "-c", CHILD, unzipped, guid, scenario], capture_output=True, text=True,
                           timeout=120)
    assert child.returncode == 0, (child.returncode, child.stderr[-2000:])
    result = json.loads(child.stdout.splitlines()[-1])
    expected, phrase = SCENARIOS[scenario]
    assert result["statuses"] == expected, result
    if phrase is not None:
        assert any(phrase in message for message in result["log"]), result["log"]


def test_parameters_carry_the_configurations_ranges_and_the_fmu_keeps_them(tmp_path):
    """A contact area of 1000 m² went through fmi2SetReal: the configuration allows 0 … 100 m²."""
    path = tmp_path / "friction.fmu"
    assert main(["fmu", "export", "nucor-testbed-friction", "--controller", "imc", "--out", str(path)]) == 0
    variables = {v.name: v for v in read_model_description(str(path)).modelVariables}
    area = FrictionConfig.model_fields["contact_area"].metadata[0]
    assert (float(variables["friction.contact_area"].min), float(variables["friction.contact_area"].max)) == (
        area.lo, area.hi)
    assert (float(variables["beam.mold_mass"].min), float(variables["beam.mold_mass"].max)) == (1e-3, 1e7)
    assert (float(variables["controller.imc_zeta"].min), float(variables["controller.imc_zeta"].max)) == (0.0, 1.0)
    parameters = [v for v in variables.values() if v.causality == "parameter"]
    assert all(v.min is not None and v.max is not None for v in parameters), "every parameter has its range"
    log: list = []
    slave, vr, _ = _slave(path, tmp_path, log)
    slave.setupExperiment(startTime=0.0)
    for name, value in (("friction.contact_area", 1000.0), ("controller.imc_zeta", 0.0),
                        ("friction.casting_speed", 2.0)):
        with pytest.raises(FMICallException):
            slave.setReal([vr[name]], [value])
    messages = " | ".join(msg for _, msg in log)
    assert "friction.contact_area = 1000 m2 rejected: must be within 0 … 100 m2" in messages
    assert "controller.imc_zeta = 0 1 rejected: must be within > 0 and <= 1" in messages
    assert "friction.casting_speed = 2 m/s rejected: must be within 1e-5 … 1 m/s" in messages
    slave.setReal([vr["friction.contact_area"]], [100.0])  # the bound itself is allowed
    # Every parameter: just beyond either end refused, each end itself taken (the same rule as the configuration).
    for v in parameters:
        lo, hi = float(v.min), float(v.max)
        for beyond in (lo - max(abs(lo), 1.0), hi + max(abs(hi), 1.0)):
            with pytest.raises(FMICallException):
                slave.setReal([vr[v.name]], [beyond])
        if v.name != "controller.imc_zeta":  # ζ > 0: its lower end is open
            slave.setReal([vr[v.name]], [lo])
        slave.setReal([vr[v.name]], [hi])
    slave.freeInstance()


def _readme_fmpy_example() -> str:
    text = README.read_text(encoding="utf-8")
    block = re.search(r"\*\*FMPy\*\* \(Python\):\s*```python\n(.*?)```", text, re.S)
    assert block, "the README's FMPy example"
    return block.group(1)


def test_the_readmes_fmpy_example_agrees_with_simulate(testbed, tmp_path, monkeypatch):
    """FMPy ignores `step_size` for co-simulation: without `output_interval` it stepped at its own default
    (16 ms) and ended 1.62 mm off `simulate`."""
    path, _ = testbed
    (tmp_path / "testbed-p.fmu").write_bytes(path.read_bytes())
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(_readme_fmpy_example(), "README.md", "exec"), scope)  # noqa: S102 - the documented code itself
    result = scope["result"]
    ref = simulate(load_preset("nucor-testbed").with_section("operation", controller="p"), 10.0).signals
    n = len(ref["time"])
    steps = np.diff(result["time"])
    assert len(result) >= n > 19000, f"{len(result)} samples: FMPy stepped at {steps[0]} s, not the 5e-4 s of simulate"
    assert np.allclose(result["time"][:n], ref["time"], rtol=0, atol=1e-9)
    for fmu_name, name in (("x_p", "piston"), ("x_m", "mold")):
        worst = np.max(np.abs(result[fmu_name][:n] - ref[name]))
        assert worst < 1e-12 and math.isfinite(worst), (fmu_name, worst)
