"""The library's own arguments (issue 31): a wrong type, a typo of a keyword, a missing or extra positional,
NaN where a finite number is meant end in one line of ``ConfigError`` naming the argument, never in a bare
TypeError, KeyError, AttributeError or a NaN result; a correct call is not changed and costs microseconds."""

from __future__ import annotations

import math
import pickle
import timeit
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import moldosc
from moldosc import arguments
from moldosc.errors import ConfigError, MoldoscError

NAN, INF = float("nan"), float("inf")


@pytest.fixture(scope="module")
def plant():
    return moldosc.load_preset("nucor-testbed")


@pytest.fixture(scope="module")
def signal():
    t = np.arange(0.0, 3.0, 5e-4)
    return t, 1.5e-3 * np.sin(2 * np.pi * 4.6 * t)


def refused(call, argument: str, *told: str) -> ConfigError:
    """The ConfigError ``call()`` raises: one line, naming ``argument`` (and ``told``), carried as ``.key``."""
    with pytest.raises(MoldoscError) as caught:
        call()
    error = caught.value
    assert isinstance(error, ConfigError), repr(error)
    message = str(error)
    assert "\n" not in message and argument in message, message
    assert error.key == argument, (error.key, message)
    for text in told:
        assert text in message, message
    return error


# One row per wrong call: (id, call(plant, t, x), the argument named, words the message holds).
CASES = [
    ("load_plant(3)", lambda p, t, x: moldosc.load_plant(3), "preset", ["3", "string"]),
    ("load_plant(unknown preset)", lambda p, t, x: moldosc.load_plant("no-such-preset"), "preset",
     ["'no-such-preset'", "nucor-testbed"]),
    ("load_plant(presett=)", lambda p, t, x: moldosc.load_plant(presett="nucor-testbed"), "presett",
     ["did you mean 'preset'"]),
    ("load_plant(config_file=3)", lambda p, t, x: moldosc.load_plant(config_file=3), "config_file", ["path"]),
    ("load_plant(overrides=str)", lambda p, t, x: moldosc.load_plant("nucor-testbed", overrides="operation.gain=1"),
     "overrides", ["list of strings"]),
    ("load_plant(overrides=[3])", lambda p, t, x: moldosc.load_plant("nucor-testbed", overrides=[3]), "overrides",
     ["item 0"]),
    ("load_preset(None)", lambda p, t, x: moldosc.load_preset(None), "name", ["None", "string"]),
    ("load_preset()", lambda p, t, x: moldosc.load_preset(), "name", ["missing"]),
    ("simulate(duration='x')", lambda p, t, x: moldosc.simulate(p, duration="x"), "duration", ["'x'", "number"]),
    ("simulate(duration=True)", lambda p, t, x: moldosc.simulate(p, duration=True), "duration", ["True"]),
    ("simulate(duration=inf)", lambda p, t, x: moldosc.simulate(p, duration=INF), "duration", ["inf", "finite"]),
    ("simulate(duraton=3)", lambda p, t, x: moldosc.simulate(p, duraton=3), "duraton", ["did you mean 'duration'"]),
    ("simulate('nucor-testbed')", lambda p, t, x: moldosc.simulate("nucor-testbed"), "plant",
     ["PlantConfig", "load_preset"]),
    ("simulate(plant, 1, 2)", lambda p, t, x: moldosc.simulate(p, 1.0, 2), "simulate", ["positional", "design"]),
    ("simulate(design=3)", lambda p, t, x: moldosc.simulate(p, design=3), "design", ["FilterDesign"]),
    ("simulate_spec(plant)", lambda p, t, x: moldosc.simulate_spec(p), "spec", ["RunSpec"]),
    ("build_spec(controller=3)", lambda p, t, x: moldosc.build_spec(p, controller=3), "controller", ["string"]),
    ("read_spec(3)", lambda p, t, x: moldosc.read_spec(3), "path", ["path"]),
    ("harmonic_analysis(strings)", lambda p, t, x: moldosc.harmonic_analysis(["a", "b"], ["c", "d"], 4.6), "t",
     ["NumPy array"]),
    ("harmonic_analysis(nan Hz)", lambda p, t, x: moldosc.harmonic_analysis(t, x, NAN), "fundamental_hz",
     ["nan", "finite"]),
    ("harmonic_analysis('4.6')", lambda p, t, x: moldosc.harmonic_analysis(t, x, "4.6"), "fundamental_hz", ["'4.6'"]),
    ("harmonic_analysis(orders=3)", lambda p, t, x: moldosc.harmonic_analysis(t, x, 4.6, orders=3), "orders",
     ["integers"]),
    ("harmonic_analysis(periods=0)", lambda p, t, x: moldosc.harmonic_analysis(t, x, 4.6, periods=0), "periods",
     ["at least 1"]),
    ("HarmonicAnalysis.amplitude(7)", lambda p, t, x: moldosc.harmonic_analysis(t, x, 4.6).amplitude(7), "order",
     ["1, 2, 3, 4, 5, 6"]),
    ("harmonic_analysis(4.6, 10)", lambda p, t, x: moldosc.harmonic_analysis(t, x, 4.6, 10), "harmonic_analysis",
     ["3 positional", "periods"]),
    ("spectrum(empty)", lambda p, t, x: moldosc.spectrum(np.array([]), np.array([]), 4.6), "t", ["empty"]),
    ("spectrum(complex)", lambda p, t, x: moldosc.spectrum(t, x + 0j, 4.6), "x", ["real"]),
    ("casting_metrics(speed < 0)", lambda p, t, x: moldosc.casting_metrics(t, x, 4.6, -1.0), "casting_speed",
     ["-1.0"]),
    ("casting_metrics(speed nan)", lambda p, t, x: moldosc.casting_metrics(t, x, 4.6, NAN), "casting_speed", ["nan"]),
    ("summarize({})", lambda p, t, x: moldosc.summarize({}, 4.6, 0.02), "signals", ["time"]),
    ("summarize(list)", lambda p, t, x: moldosc.summarize([t, x], 4.6, 0.02), "signals", ["dict"]),
    ("diagnose_signals(strings)", lambda p, t, x: moldosc.diagnose_signals("a", "b", "c"), "t", ["NumPy array"]),
    ("design_filters(None)", lambda p, t, x: moldosc.design_filters(None), "plant", ["None", "PlantConfig"]),
    ("check_condition(nan)", lambda p, t, x: moldosc.check_condition(p, NAN), "frequency_hz", ["nan"]),
    ("check_condition(simulate='no')", lambda p, t, x: moldosc.check_condition(p, 9.2, simulate="no"), "simulate",
     ["True or False"]),
    ("beam_model(n='35')", lambda p, t, x: moldosc.beam_model(p, "fd", n="35"), "n", ["'35'", "integer"]),
    ("beam_model(n=35.0)", lambda p, t, x: moldosc.beam_model(p, "fd", n=35.0), "n", ["integer"]),
    ("beam_model('nucor-testbed')", lambda p, t, x: moldosc.beam_model("nucor-testbed"), "plant", ["PlantConfig"]),
    ("static_sag(nan)", lambda p, t, x: moldosc.beam_model(p, "fd", 35).static_sag(NAN), "x_p", ["nan", "finite"]),
    # Found by the random test below: far outside the beam, the linear solution overflowed into a NaN force.
    ("static_sag(1e289)", lambda p, t, x: moldosc.beam_model(p, "fd", 35).static_sag(1e289), "x_p", ["half length"]),
    ("static_deflection(inf)", lambda p, t, x: moldosc.beam_model(p, "fd", 35).static_deflection(INF), "x_p",
     ["inf"]),
    ("FdBeam(n='35')", lambda p, t, x: moldosc.FdBeam(p.beam, "35"), "n", ["integer"]),
    # Found by trying every parameter of the façade with values of every kind: the core's ParameterError (no
    # MoldoscError), NumPy's ValueError or TypeError, SciPy's, a ZeroDivisionError, a NaN response.
    ("FdBeam(n=3)", lambda p, t, x: moldosc.FdBeam(p.beam, 3), "n", ["from 4 to 20000"]),
    ("FdBeam(scheme='x')", lambda p, t, x: moldosc.FdBeam(p.beam, 12, "x"), "scheme", ["fd-collocated"]),
    ("AnalyticBeam(plant)", lambda p, t, x: moldosc.AnalyticBeam(p), "config", ["BeamConfig"]),
    ("response(nan)", lambda p, t, x: moldosc.beam_model(p).response(np.array([1j, NAN])), "s", ["finite"]),
    ("response('a')", lambda p, t, x: moldosc.beam_model(p, "fd", 12).response("a"), "s", ["complex"]),
    ("build_spec(max_step=-1)", lambda p, t, x: moldosc.build_spec(p, max_step=-1.0), "max_step", ["> 0"]),
    ("build_spec(integrator='x')", lambda p, t, x: moldosc.build_spec(p, integrator="x"), "integrator", ["rk4"]),
    ("build_spec(probe at 0 Hz)", lambda p, t, x: moldosc.build_spec(p, probe=(1e-5, 0.0, 0.0)), "probe",
     ["frequency_hz", "> 0"]),
    ("build_spec(probe of 5 m)", lambda p, t, x: moldosc.build_spec(p, probe=(5.0, 9.2, 0.0)), "probe",
     ["half stroke"]),
    ("tune(rtol=1e-300)", lambda p, t, x: moldosc.tune(p, "mold_damping", target_peak_gain=40.0, rtol=1e-300),
     "rtol", ["at least"]),
    ("default_duration(law_decay=0)", lambda p, t, x: moldosc.default_duration(p, 0.0), "law_decay", ["> 0"]),
    ("discretization_study(ns=array)", lambda p, t, x: moldosc.discretization_study(p, np.array([8, 12])), "ns",
     ["tolist"]),
    ("discretization_study(model='x')", lambda p, t, x: moldosc.discretization_study(p, [8], model="x"), "model",
     ["spectral"]),
    ("spectrum(fmax_hz=1e300)", lambda p, t, x: moldosc.spectrum(t, x, 4.6, fmax_hz=1e300), "fmax_hz", ["memory"]),
    ("spectrum(fundamental_hz=4e4)", lambda p, t, x: moldosc.spectrum(t, x, 4e4), "fundamental_hz", ["usable"]),
    ("frequency_response(fmin=10**30)", lambda p, t, x: moldosc.frequency_response(moldosc.beam_model(p), 10**30),
     "fmin", ["64 bits", "float"]),
    ("static_sag(10**400)", lambda p, t, x: moldosc.beam_model(p, "fd", 35).static_sag(10**400), "x_p",
     ["1329"]),
    ("beam_model(n=2**70)", lambda p, t, x: moldosc.beam_model(p, "fd", 2**70), "n", ["64 bits"]),
    ("frequency_response(None)", lambda p, t, x: moldosc.frequency_response(None), "model", ["beam model"]),
    ("resonance(points='a')", lambda p, t, x: moldosc.resonance(moldosc.beam_model(p), points="a"), "points",
     ["integer"]),
    ("modes(plant)", lambda p, t, x: moldosc.modes(p), "beam", ["FdBeam"]),
    ("analytic_modes(nan)", lambda p, t, x: moldosc.analytic_modes(moldosc.beam_model(p, "analytic"), NAN),
     "fmax_hz", ["nan"]),
    ("discretization_study(ns='a')", lambda p, t, x: moldosc.discretization_study(p, ns="a"), "ns",
     ["list of integers"]),
    ("default_duration('x')", lambda p, t, x: moldosc.default_duration("x"), "plant", ["PlantConfig"]),
    ("run_filter_case(None)", lambda p, t, x: moldosc.run_filter_case(None), "plant", ["PlantConfig"]),
    ("tune(param=3)", lambda p, t, x: moldosc.tune(p, 3, target_resonance_hz=9.2), "param", ["string"]),
    ("robustness(vary=3)", lambda p, t, x: moldosc.robustness(p, vary=3), "vary", ["list of strings"]),
    ("space_of(grids=str)", lambda p, t, x: moldosc.space_of(p, grids="operation.gain=0.5:0.7:3"), "grids",
     ["list of strings"]),
    ("sweep(space=None)", lambda p, t, x: moldosc.sweep(p, None), "space", ["ParameterSpace"]),
    ("sweep(scheduler=array)", lambda p, t, x: moldosc.sweep(p, moldosc.space_of(p, ["operation.gain=0.5:0.7:2"]),
                                                             scheduler=np.zeros(2)), "scheduler", ["'serial'"]),
    ("prepare(matched=1)", lambda p, t, x: moldosc.prepare(p, matched=1), "matched", ["True or False"]),
]


@pytest.mark.parametrize("call, argument, told", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_wrong_argument_is_one_line_naming_it(plant, signal, call, argument, told):
    refused(lambda: call(plant, *signal), argument, *told)


def test_a_typo_lists_the_valid_names_and_a_missing_argument_the_parameters(plant):
    error = refused(lambda: moldosc.harmonic_analysis(np.zeros(3), np.zeros(3), 4.6, period=10), "period")
    assert "did you mean 'periods'" in str(error) and "orders" in str(error)
    error = refused(lambda: moldosc.casting_metrics(np.zeros(3), np.zeros(3)), "frequency_hz")
    assert "missing" in str(error) and "casting_speed" in str(error)
    # A keyword that repeats a positional is named too.
    refused(lambda: moldosc.simulate(plant, 1.0, duration=2.0), "duration", "twice")


def test_a_value_whose_repr_fails_is_named_by_its_type():
    class Odd:
        def __repr__(self):
            raise RuntimeError("no repr")

    refused(lambda: moldosc.load_preset(Odd()), "name", "<Odd instance")


def test_a_long_value_is_shortened_in_the_message():
    error = refused(lambda: moldosc.load_preset(["x" * 500] * 100), "name")
    message = str(error)
    assert len(message) < 300 and ("…" in message or "..." in message), message


def test_a_correct_call_is_unchanged_and_costs_microseconds(plant, signal):
    t, x = signal
    from moldosc.analysis.harmonics import harmonic_analysis as unchecked
    from moldosc.beam import beam_model as unchecked_model

    assert moldosc.harmonic_analysis(t, x, 4.6, periods=5) == unchecked(t, x, 4.6, periods=5)
    assert moldosc.beam_model(plant, "fd", 35).static_sag(1e-3) == unchecked_model(plant, "fd", 35).static_sag(1e-3)
    assert moldosc.load_plant("nucor-testbed", overrides=["beam.mold_mass=2000"]).beam.mold_mass == 2000
    # The façade keeps the names and signatures: help() and IDEs show the function's own.
    import inspect

    from moldosc.simulate import simulate as unchecked_simulate
    assert inspect.signature(moldosc.simulate) == inspect.signature(unchecked_simulate)
    assert moldosc.simulate.__doc__ == unchecked_simulate.__doc__ and moldosc.simulate.__name__ == "simulate"
    # What the check adds to a call with valid arguments: microseconds, against a cheap function.
    def cheap(plant, duration: float | None = None, *, matched: bool = False, n: int = 3) -> int:
        return 1

    checked = arguments.checked(cheap)
    checked(plant, 1.0, matched=True, n=4)  # the first call reads the annotations
    per_call = min(timeit.repeat(lambda: checked(plant, 1.0, matched=True, n=4), number=2000, repeat=5)) / 2000
    bare = min(timeit.repeat(lambda: cheap(plant, 1.0, matched=True, n=4), number=2000, repeat=5)) / 2000
    assert per_call - bare < 20e-6, per_call - bare


def test_every_kind_of_annotation_is_checked():
    """What the façade's functions do not use yet: Literal choices, fixed tuples, paths, Optional mappings (the
    annotations are read in this module's namespace: its imports are at the top)."""
    def f(kind: Literal["fd", "spectral"], probe: tuple[float, float, float], names: Sequence[str] = (),
          where: str | Path | None = None, table: dict[str, float] | None = None) -> str:
        return kind

    g = arguments.checked(f)
    assert g("fd", (1.0, 2, 3.0), ["a"], Path("x"), {"a": 1.0}) == "fd"
    for call, argument, told in [
        (lambda: g("fdd", (1.0, 2.0, 3.0)), "kind", "one of 'fd', 'spectral'"),
        (lambda: g(True, (1.0, 2.0, 3.0)), "kind", "one of"),
        (lambda: g("fd", (1.0, 2.0)), "probe", "not of 2"),
        (lambda: g("fd", (1.0, NAN, 3.0)), "probe", "item 1 = nan"),
        (lambda: g("fd", (1.0, 2.0, 3.0), names=("a", 3)), "names", "item 1 = 3"),
        (lambda: g("fd", (1.0, 2.0, 3.0), where=3.5), "where", "a string, a path or None"),
        (lambda: g("fd", (1.0, 2.0, 3.0), table={"a": "b"}), "table", "'a' = 'b'"),
        (lambda: g("fd", (1.0, 2.0, 3.0), table={1: 1.0}), "table", "key 1"),
    ]:
        refused(call, argument, told, "f()")


def test_an_error_raised_inside_the_function_passes_through_unchanged(plant):
    class Inner(RuntimeError):
        pass

    def fails(x: float) -> None:
        raise Inner("from inside")

    with pytest.raises(Inner, match="from inside"):
        arguments.checked(fails)(1.0)
    # And a library error raised by the function itself is its own (here: the preset's range of the duration).
    refused(lambda: moldosc.simulate(plant, duration=-1.0), "duration", "-1")


def test_wrapped_functions_still_pickle_by_name():
    """A façade function pickles by reference (multiprocessing, Dask): it is found under its name."""
    assert pickle.loads(pickle.dumps(moldosc.harmonic_analysis)) is not None


#: Values of every kind, mostly wrong for whatever they are given to.
ANYTHING = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.binary(max_size=4), st.complex_numbers(), st.lists(st.one_of(st.integers(), st.text(max_size=3)), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2), st.just(object()), st.just(np.array([])),
    st.just(np.array(["a"])), st.just(np.array([1 + 1j])), st.just(np.zeros((2, 2))),
)


def _only_moldosc_errors(call) -> None:
    try:
        result = call()
    except MoldoscError as error:
        assert "\n" not in str(error)
        return
    # A value that happens to be valid gives a result: never a NaN.
    for value in vars(result).values() if hasattr(result, "__dict__") else ():
        if isinstance(value, float):
            assert not math.isnan(value), result


@given(position=st.integers(0, 5), value=ANYTHING)
def test_random_arguments_to_the_analyses_end_in_moldosc_errors(position, value):
    t = np.arange(0.0, 3.0, 5e-4)
    x = 1.5e-3 * np.sin(2 * np.pi * 4.6 * t)
    args: list = [t, x, 4.6, 0.02]
    if position < 4:
        args[position] = value
        _only_moldosc_errors(lambda: moldosc.harmonic_analysis(*args[:3]))
        _only_moldosc_errors(lambda: moldosc.casting_metrics(*args))
        _only_moldosc_errors(lambda: moldosc.spectrum(*args[:3], fmax_hz=20.0))
    elif position == 4:
        _only_moldosc_errors(lambda: moldosc.harmonic_analysis(t, x, 4.6, periods=value))
        _only_moldosc_errors(lambda: moldosc.harmonic_analysis(t, x, 4.6, orders=value))
    else:
        _only_moldosc_errors(lambda: moldosc.harmonic_analysis(t, x, 4.6, end=value))


@given(which=st.sampled_from(["preset", "config_file", "overrides", "static_sag", "n", "model", "sim"]),
       value=ANYTHING)
def test_random_arguments_to_the_plant_functions_end_in_moldosc_errors(plant, which, value):
    if which in ("preset", "config_file", "overrides"):
        kwargs = {"preset": "nucor-testbed"} if which != "preset" else {}
        _only_moldosc_errors(lambda: moldosc.load_plant(**kwargs, **{which: value}))
    elif which == "static_sag":
        _only_moldosc_errors(lambda: moldosc.beam_model(plant, "fd", 12).static_sag(value))
    elif which == "n":
        _only_moldosc_errors(lambda: moldosc.beam_model(plant, "fd", value))
    elif which == "model":
        _only_moldosc_errors(lambda: moldosc.beam_model(plant, value))
    elif not (isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        # A positive duration would run a simulation: everything else is refused before any work.
        _only_moldosc_errors(lambda: moldosc.simulate(plant, value))


def test_an_annotation_the_module_cannot_resolve_is_left_unchecked_not_an_error():
    def f(a: Unknown, b: int = 1) -> int:  # noqa: F821 (a name only a type checker would import)
        return b

    g = arguments.checked(f)
    assert g(object(), 2) == 2
    refused(lambda: g(object(), b="2"), "b", "integer")


def test_every_function_the_facade_exports_is_checked():
    """A function added to the façade without the check would bring back the bare errors."""
    import inspect

    functions = [name for name in moldosc.__all__ if inspect.isfunction(getattr(moldosc, name))]
    assert len(functions) >= 27, functions
    unchecked = [name for name in functions if not hasattr(getattr(moldosc, name), "__wrapped__")]
    assert not unchecked, unchecked
    for beam_method in (moldosc.FdBeam.__init__, moldosc.FdBeam.static_sag, moldosc.FdBeam.static_deflection,
                        moldosc.AnalyticBeam.__init__):
        assert hasattr(beam_method, "__wrapped__"), beam_method


def _cheap_calls(plant):
    """``(function, valid keyword arguments)`` of the façade's functions that answer in well under a second."""
    t = np.arange(0.0, 3.0, 5e-4)
    x = 1.5e-3 * np.sin(2 * np.pi * 4.6 * t)
    signals = {"time": t, "piston": x, "piston_velocity": x, "mold": x, "mold_velocity": x}
    analytic = moldosc.beam_model(plant, "analytic")
    return [
        (moldosc.load_plant, {"preset": "nucor-testbed"}),
        (moldosc.load_preset, {"name": "nucor-testbed"}),
        (moldosc.harmonic_analysis, {"t": t, "x": x, "fundamental_hz": 4.6}),
        (moldosc.spectrum, {"t": t, "x": x, "fundamental_hz": 4.6}),
        (moldosc.casting_metrics, {"t": t, "mold_velocity": x, "frequency_hz": 4.6, "casting_speed": 0.02}),
        (moldosc.summarize, {"signals": signals, "fundamental_hz": 4.6, "casting_speed": 0.02}),
        (moldosc.beam_model, {"plant": plant, "model": "fd", "n": 12}),
        (moldosc.frequency_response, {"model": analytic, "points": 50}),
        (moldosc.resonance, {"model": analytic, "points": 50}),
        (moldosc.analytic_modes, {"beam": analytic, "fmax_hz": 50.0}),
        (moldosc.build_spec, {"plant": plant}),
        (moldosc.read_spec, {"path": "/nonexistent/run.json"}),
    ]


@given(data=st.data())
def test_random_values_for_any_parameter_end_in_moldosc_errors(plant, data):
    import inspect

    function, kwargs = data.draw(st.sampled_from(_cheap_calls(plant)), label="function")
    name = data.draw(st.sampled_from(list(inspect.signature(function).parameters)), label="parameter")
    _only_moldosc_errors(lambda: function(**{**kwargs, name: data.draw(ANYTHING, label="value")}))
