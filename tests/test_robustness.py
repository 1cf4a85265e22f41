"""Robustness of the filter design: bounds found by the linearised poles and checked by direct simulations on both
sides; the removal bound by the runs that define it; the study's answer as the issue's JSON."""

import json
import math

import numpy as np
import pytest

from moldosc.cli import main
from moldosc.config import load_preset
from moldosc.engine import build_spec, run
from moldosc.errors import ConfigError
from moldosc.sweeps.confirm import confirmation, growth_rate, harmonic_ratio, steady_lag
from moldosc.sweeps.evaluate import loop_poles, plant_at
from moldosc.sweeps.robustness import _designs, robustness, verdict

CASTER = load_preset("nucor-caster")


@pytest.fixture(scope="module")
def caster_mass():
    """The caster's design at ζ = 0.05 with a lighter mold: its resonance rises onto the filter's pole."""
    return robustness(CASTER, ["beam.mold_mass=-20%:+0%"], zetas=[0.05], samples=2, scheduler="serial")


def _fixed_design(study) -> object:
    entry = study.by_zeta[0]
    from moldosc.prepare import match_resonance

    nominal = match_resonance(CASTER)[0].with_section("operation", match_resonance=None)
    return nominal.with_section("operation", controller="imc", imc_zeta=entry["zeta"], imc_phases=entry["phases_deg"])


def test_a_stability_bound_is_where_direct_simulations_change_from_decaying_to_growing(caster_mass):
    bound = caster_mass.by_zeta[0]["bounds"]["beam.mold_mass"]
    low = bound["stable_low"]
    nominal = caster_mass.nominal["beam.mold_mass"]
    assert 0.8 * nominal < low < 0.9 * nominal
    assert bound["stable_low_limited_by"] == "unstable pole"
    assert "crosses into the right half plane" in bound["stable_low_limit"]
    assert "resonance" in bound["stable_low_limit"]
    design = _fixed_design(caster_mass)
    width = 0.2 * nominal
    rates = {}
    for side, mass in (("inside", low + 0.03 * width), ("outside", low - 0.03 * width)):
        plant = plant_at(design, {"beam.mold_mass": mass})
        linear = complex(loop_poles(plant, "imc").poles[0]).real
        try:
            result = run(build_spec(plant, controller="imc", duration_s=80.0), plant)
            measured = growth_rate(result.signals["time"], result.signals["piston"], 4.35)
        except Exception as exc:  # noqa: BLE001 (outside, the run may leave the stroke: growth beyond measure)
            assert side == "outside", exc
            measured = math.inf
        rates[side] = (linear, measured)
    (lin_in, meas_in), (lin_out, meas_out) = rates["inside"], rates["outside"]
    assert lin_in < 0 < lin_out
    assert meas_in < 0 < meas_out
    # Where it is measured, the decay is the linearised one (the departure from the orbit is small there).
    assert meas_in == pytest.approx(lin_in, rel=0.3)
    # The study's own confirming runs agree.
    [confirmation] = caster_mass.by_zeta[0]["confirmations"]
    assert confirmation["confirmed"]
    assert (confirmation["inside_measured"], confirmation["outside_measured"]) in {("decays", "grows"),
                                                                                    ("decays", "stops")}
    assert confirmation["inside_rate"] < 0 and confirmation["rule"]


def test_the_removal_bound_is_the_runs_verdict(caster_mass):
    bound = caster_mass.by_zeta[0]["bounds"]["beam.mold_mass"]
    low, stable_low = bound["low"], bound["stable_low"]
    assert stable_low < low  # removal needs more than stability: the time to remove it
    design = _fixed_design(caster_mass)
    within = caster_mass.within_s
    nominal = caster_mass.nominal["beam.mold_mass"]
    inside, _, _ = harmonic_ratio(plant_at(design, {"beam.mold_mass": low + 0.01 * nominal}), within)
    outside, _, _ = harmonic_ratio(plant_at(design, {"beam.mold_mass": low - 0.01 * nominal}), within)
    assert inside <= 0.1 < outside
    assert bound["low_limited_by"] == "harmonic not removed"
    assert "below P control" in bound["low_limit"]


def test_the_steady_lag_is_whole_periods_and_whole_steps():
    # 4.6 Hz at 2 kHz: 434.78 steps a period; 23 periods are 10 000 steps.
    assert steady_lag(4.6, 1 / 2000) == pytest.approx(23 / 4.6)
    assert steady_lag(5.0, 1 / 2000) == pytest.approx(0.2)


def test_growth_rate_of_an_exact_decaying_departure():
    t = np.arange(0, 40, 1 / 2000)
    x = 3e-3 * np.sin(2 * np.pi * 4.6 * t) + 1e-4 * np.exp(-0.3 * t) * np.sin(2 * np.pi * 9.13 * t)
    assert growth_rate(t, x, 4.6) == pytest.approx(-0.3, rel=1e-3)


def test_the_study_answers_in_the_issues_json(capsys):
    code = main(["robustness", "severstal", "--vary", "beam.mold_mass=±10%", "--zeta", "0.1,0.2", "--samples", "4",
                 "--scheduler", "serial", "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= {"bounds", "fraction_unstable", "worst_case", "by_zeta"}
    assert set(data["bounds"]["beam.mold_mass"]) >= {"low", "high", "limited_by"}
    assert [z["zeta"] for z in data["by_zeta"]] == [0.1, 0.2]
    assert data["bounds"] == data["by_zeta"][0]["bounds"]
    # The quantity engineers think in beside each bound: a lighter mold resonates higher.
    b = data["bounds"]["beam.mold_mass"]
    assert b["resonance_hz_low"] > b["resonance_hz_high"]


@pytest.mark.parametrize("vary, expected", [
    (["beam.mold_mass=2500:3000"], "must hold the nominal"),
    (["beam.mold_mass=±10%", "beam.mold_mass=±5%"], "twice"),
    (["beam.mold_mass"], "KEY=RANGE"),
    (["beam.mold_mass=-200:2300"], "beam.mold_mass = -200"),
])
def test_bad_variations_are_refused_before_any_work(vary, expected):
    with pytest.raises(ConfigError, match=expected):
        robustness(CASTER, vary, samples=2, scheduler="serial")


@pytest.mark.parametrize("options, expected", [
    ({"zetas": [0.1, 0.1]}, "given twice"),
    ({"within": 0.5}, "within = 0.5 s: the removal is judged over the last 10 periods"),
    ({"within": 1e5}, "… 600 s"),
    ({"samples": 6}, "power of 2 .e.g. 4 or 8.$"),
])
def test_bad_study_settings_are_refused_before_any_work(options, expected):
    with pytest.raises(ConfigError, match=expected):
        robustness(CASTER, ["beam.mold_mass=±10%"], scheduler="serial", **{"samples": 2, **options})


def test_filters_off_the_harmonics_are_refused():
    plant = CASTER.with_section("operation", imc_frequencies=[9.0])
    with pytest.raises(ConfigError, match="not a harmonic"):
        robustness(plant, ["beam.mold_mass=±10%"], samples=2, scheduler="serial")


@pytest.fixture(scope="module")
def testbed_design():
    """The testbed's filter at ζ = 0.1 designed at nominal (the mold mass matched to 9.2 Hz), as a study holds it."""
    from moldosc.analysis.settling import default_duration
    from moldosc.config import validate_plant
    from moldosc.prepare import match_resonance

    plant = match_resonance(load_preset("nucor-testbed"))[0]
    plant = plant.with_section("operation", match_resonance=None, controller="imc", imc_phases=None)
    design = validate_plant(_designs(plant, {}, [0.1])["0.1"], "design")
    return design, default_duration(design)


@pytest.mark.parametrize("mass", [5500.0, 7000.0])
def test_a_saturating_orbit_that_repeats_is_saturated_and_removed_not_unstable(testbed_design, mass):
    # The spool reaches its limit every period of these heavy molds' orbits: the averaged Jacobian's pole is
    # positive and meaningless there; the nonlinear run settles to a periodic motion and removes the harmonic.
    design, within = testbed_design
    v = verdict(design, {"beam.mold_mass": mass}, within)
    assert v.saturated and v.loop.orbit == "saturated"
    assert v.departure is not None and v.departure.rate is not None and v.departure.rate < -0.5
    assert v.stable and v.removed and v.cause is None
    assert v.ratio < 1e-2  # the harmonic ≥ 100× below P control's
    entry = v.to_dict()
    assert entry["saturated"] and entry["stable"] and entry["removed"] and entry["departure_rate"] < 0
    # The run itself, read directly: the piston's departure from its periodic motion falls over the run.
    result = run(build_spec(v.plant, controller="imc", duration_s=within), v.plant)
    t, x = result.signals["time"], result.signals["piston"]
    assert growth_rate(t, x, 4.6) == pytest.approx(v.departure.rate, rel=1e-9)
    # The stroke it makes is reported beside the verdict (near the resonance it is not the one asked).
    from moldosc.analysis.harmonics import harmonic_analysis

    made = harmonic_analysis(t, x, 4.6, periods=10, orders=(1,)).harmonics[0].amplitude
    assert entry["piston_following"] == pytest.approx(made / 3e-3, rel=1e-12)
    assert np.abs(result.signals["spool"][t > 0.8 * within]).max() >= 0.999 * v.plant.servo.spool_limit


RUN = {"measured": True, "duration_s": 40.0}


@pytest.mark.parametrize("inside, outside, measured, verdict_", [
    # The two cases the issue found: a "bound" with the runs decaying on both sides, and growing on both.
    ({"measured_rate": -0.91, **RUN}, {"measured_rate": -0.019, **RUN}, ("decays", "decays"), False),
    ({"measured_rate": 0.015, **RUN}, {"measured_rate": 0.033, **RUN}, ("grows", "grows"), False),
    ({"measured_rate": -0.4, **RUN}, {"measured_rate": 0.2, **RUN}, ("decays", "grows"), True),
    ({"measured_rate": None, **RUN}, {"diverged": "simulation stopped at t = 3 s"}, ("decays", "stops"), True),
    ({"measured_rate": None, "measured": False}, {"measured_rate": 0.2, **RUN}, ("unmeasured", "grows"), False),
    (None, {"measured_rate": 0.2, **RUN}, ("unmeasured", "grows"), False),
    # The independent tester's case: +1.7e-6 1/s over 120 s is no growth (the departure changes by 2e-4).
    ({"measured_rate": -1.37, **RUN}, {"measured_rate": 1.69e-6, "measured": True, "duration_s": 120.0},
     ("decays", "flat"), False),
])
def test_a_bound_is_confirmed_only_by_the_signs_the_bound_predicts(inside, outside, measured, verdict_):
    found = confirmation(inside, outside)
    assert (found["inside_measured"], found["outside_measured"]) == measured
    assert found["confirmed"] is verdict_
    assert "decays inside" in found["rule"] and "grows outside" in found["rule"]
