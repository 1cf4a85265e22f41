"""Mold-referenced tracking of a non-sinusoidal waveform (SPEC §7): exact in
the linear loop, the targets on the nonlinear testbed, model error, frequency
scheduling, the design's exact poles against the simulated convergence, and
the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from moldosc import _core
from moldosc.analysis.casting import skewed_negative_strip_time
from moldosc.analysis.condition import linear_loop
from moldosc.analysis.sliding import reference_phase
from moldosc.analysis.waveform import cycle_errors
from moldosc.beam import lever_ratio, tracking_response
from moldosc.config import load_preset
from moldosc.design import ConditionViolated, _linearised_on, _with_filters
from moldosc.engine import build_spec
from moldosc.errors import ConfigError
from moldosc.prepare import prepare
from moldosc.simulate import simulate
from moldosc.waveform_case import largest_cycle_error, run_waveform_case

CASE = "nucor-testbed-nonsinusoidal"


@pytest.fixture(scope="module")
def case():
    return run_waveform_case(load_preset(CASE))


def test_in_the_linear_loop_the_corrected_reference_gives_the_mold_the_intended_harmonics():
    """The orbit-linearised plant under the law's internal models, driven by the corrected reference
    ``Σ ρ_k P_k``: the mold's phasor at every tracked order is ``H(0) P_k`` to the sampling's images (the
    sampled mold over the sampled piston differs from the beam's ``H(jkω)`` by ~1e-5), where the
    uncorrected reference (piston-referenced tracking) puts 2.6 strokes at the resonant 2nd harmonic."""
    plant = prepare(load_preset(CASE).with_section("operation", tracking_adaptation_rate=None), duration=40.0).plant
    op, lin = plant.operation, _linearised_on(plant)
    loop = linear_loop(_with_filters(lin, [], []), "orbit", with_mold=True)
    loop = loop.with_law_of(_with_filters(lin, op.filter_frequencies, list(op.imc_phases)))
    a, b, c, d = loop.law
    ny, nl = loop.phi.shape[0], a.shape[0]
    closed = np.block([[loop.phi - d * np.outer(loop.gamma, loop.output), np.outer(loop.gamma, c)],
                       [-np.outer(b, loop.output), a]])
    drive = np.concatenate([d * loop.gamma, b])
    lever = lever_ratio(plant)
    table = tracking_response(plant, op.tracking_orders, (1.0, 1.0))
    stroke = 2 * op.reference_amplitude
    p = _core.waveform_harmonics(json.dumps(op.waveform.to_spec()), op.tracking_orders) * op.reference_amplitude
    for k in range(1, op.tracking_orders + 1):
        z = np.exp(2j * np.pi * k * op.reference_frequency * loop.period)
        x = np.linalg.solve(z * np.eye(ny + nl) - closed, drive)[:ny]
        piston, mold = loop.output @ x, loop.mold_output @ x
        assert abs(piston - 1) < 1e-9  # the internal model at the order: the piston follows exactly
        rho = lever / complex(table[k - 1][0][1], table[k - 1][0][2])
        assert abs(mold * rho * p[k] - lever * p[k]) < 2e-5 * stroke
        if k == 2:
            assert abs(mold * p[k] - lever * p[k]) > 2 * stroke


def test_the_mold_follows_the_skewed_waveform_on_the_nonlinear_testbed(case):
    runs = {r.key: r for r in case.runs}
    track = runs["mold_tracking"].summary
    assert track is not None and track.waveform_error is not None
    assert track.waveform_error.rms <= 0.005
    assert track.casting.negative_strip_time == pytest.approx(track.intended.negative_strip_time, rel=0.01)
    op = case.matched.operation
    assert track.intended.negative_strip_time == pytest.approx(skewed_negative_strip_time(
        2 * op.reference_amplitude * abs(case.lever), op.reference_frequency, op.casting_speed, op.waveform.alpha),
        rel=1e-6)
    for key in ("p", "imc", "piston_tracking"):
        other = runs[key]
        if other.summary is None:  # the beam's resonance drove the piston to its stroke end
            assert "end of its stroke" in other.stopped
        else:
            assert other.summary.waveform_error.rms >= 10 * track.waveform_error.rms
    # At the tracked orders the internal models leave (nearly) nothing; what remains lies above them.
    orders = {h.order: h.amplitude for h in track.waveform_error.harmonics.harmonics}
    stroke = track.waveform_error.stroke_m
    assert orders[1] < 1e-5 * stroke and orders[3] < 1e-5 * stroke


def test_the_measured_mold_corrects_a_model_ten_percent_off(case):
    model_only, measured = (r.summary for r in case.model_error)
    assert measured.waveform_error.rms <= 0.005
    assert measured.casting.negative_strip_time == pytest.approx(measured.intended.negative_strip_time, rel=0.01)
    # Without the measurement the same model error leaves its residual (the 2nd harmonic, near the resonance).
    assert model_only.waveform_error.rms > 10 * measured.waveform_error.rms


def test_scheduling_the_frequency_stays_bumpless(case):
    """4.6 → 5 Hz over 20 s: no cycle's waveform error leaves the steady-state target on the way."""
    assert case.schedule[-1][1] == pytest.approx(5.0)
    assert largest_cycle_error(case.schedule_errors, case.schedule[1][0]) <= 0.005
    end = case.scheduled.summary
    assert end.casting.negative_strip_time == pytest.approx(end.intended.negative_strip_time, rel=0.01)


def test_the_designs_exact_pole_predicts_the_simulated_convergence():
    """The linearised loop's slowest pole (learning included) against the decay of the per-cycle error in
    the nonlinear simulation: within 20 %."""
    result = simulate(load_preset(CASE), 60.0)
    s = result.signals
    errors = cycle_errors(s["time"], s["mold"], s["reference"], reference_phase(s["time"], None, 4.6),
                          lever_ratio(result.config), 6e-3)
    final = errors.rms[-20:].mean()
    sel = (errors.time > 15) & (errors.time < 35)
    decaying = np.sqrt(np.maximum(errors.rms[sel] ** 2 - final ** 2, 1e-30))
    rate = np.polyfit(errors.time[sel], np.log(decaying), 1)[0]
    pole = result.design.tracking_poles[0][1]
    assert rate == pytest.approx(pole.real, rel=0.2)


def test_a_design_that_cannot_be_stabilised_says_why():
    wide = load_preset(CASE).with_section("operation", imc_zeta=0.1)
    with pytest.raises(ConditionViolated, match="growing pole.*smaller operation.imc_zeta"):
        prepare(wide, duration=10.0)


def _spec():
    return json.loads(prepare(load_preset(CASE), duration=2.0).spec.text)


@pytest.mark.parametrize(("edit", "words"), [
    (lambda s: s["controller"]["filters"].pop(), "no filter at order"),
    (lambda s: s["controller"]["filters"][0].update(frequency_hz=9.3), "filters[0].frequency_hz"),
    (lambda s: s["controller"].update(follow_reference=False), "controller.follow_reference"),
    (lambda s: s.update(reference={"kind": "held", "value": 0.0}), "held"),
    (lambda s: s["reference"].update(frequency_schedule=[[0.0, 4.6], [1.0, 4.9]]), "tracking.response[0]"),
    (lambda s: s["controller"]["tracking"].update(adaptation_rate_per_s=500.0), "adaptation_rate_per_s"),
    (lambda s: s["controller"]["tracking"].update(estimation_rate_per_s=None), "give both"),
    (lambda s: s["controller"].update(kind="imc"), "controller.tracking"),
])
def test_a_spec_the_tracking_law_cannot_run_is_refused_by_key(edit, words):
    spec = _spec()
    edit(spec)
    with pytest.raises(_core.ParameterError, match=words.replace("[", r"\[").replace("]", r"\]")):
        _core.Simulation(json.dumps(spec))


def test_the_tracking_law_needs_to_follow_the_reference():
    with pytest.raises(ConfigError, match="imc_follow_reference"):
        load_preset(CASE).with_section("operation", imc_follow_reference=False)


def test_the_laws_state_restores_bit_for_bit():
    """Snapshot after the learning has started, run on, restore, run again: the same samples."""
    sim = _core.Simulation(build_spec(prepare(load_preset(CASE), duration=5.0).plant, duration_s=5.0).text)
    sim.run(4000)
    snap = sim.snapshot()
    first = sim.run(1000)
    sim.restore(snap)
    assert np.array_equal(sim.run(1000), first)


def test_a_sweep_of_the_tracking_law_takes_every_metric_but_poles(tmp_path):
    from moldosc.cli import main
    from moldosc.sweeps.evaluate import METRICS, metrics_for

    assert metrics_for("mold-tracking") == [m for m in METRICS if m != "poles"]
    assert metrics_for("imc") == list(METRICS)
    assert main(["sweep", CASE, "--grid", "beam.mold_mass=-5%:+5%:2", "--metric", "poles", "--scheduler", "serial",
                 "--out", str(tmp_path / "unused.parquet")]) == 2
    assert not list(tmp_path.iterdir())


def test_a_wide_schedule_writes_a_spec_that_reads_back(tmp_path):
    """The beam's response is tabulated where it turns (a few hundred points over 4.6 … 30 Hz, not a uniform grid
    of megabytes), so --write-spec stays readable by --spec; the design is checked every 2 % of the schedule and
    refuses the band where a pole grows, which nine points spread over it jumped over."""
    from moldosc.cli import main

    wide = [[0.0, 4.6], [5.0, 4.6], [25.0, 30.0]]
    with pytest.raises(ConditionViolated, match="growing pole"):
        prepare(load_preset(CASE).with_section("operation", frequency_schedule=wide), duration=30.0)
    path = tmp_path / "spec.json"
    mild = '[[0,4.6],[5,4.6],[15,4.7]]'
    assert main(["simulate", CASE, "--set", f"operation.frequency_schedule={mild}", "--write-spec", str(path)]) == 0
    assert path.stat().st_size < 200_000
    assert main(["simulate", "--spec", str(path), "--duration", "20", "--json"]) == 0


def test_the_default_duration_waits_for_the_designs_slowest_pole():
    slow = prepare(load_preset(CASE).with_section("operation", tracking_adaptation_rate=10.0))
    decay = -max(p.real for _, p in slow.design.tracking_poles)
    assert slow.spec.duration_s >= 6.0 / decay


def test_the_case_without_a_mold_measurement_says_so_and_a_refused_law_fails_the_case():
    case = run_waveform_case(load_preset(CASE).with_section("operation", tracking_adaptation_rate=False))
    measured = {r.key: r for r in case.runs}["mold_tracking"]
    assert measured.result is None and "not measured" in measured.stopped
    assert case.tracking.key == "mold_tracking_model" and case.tracking.summary.waveform_error.rms <= 0.005
    with pytest.raises(ConditionViolated):
        run_waveform_case(load_preset(CASE).with_section("operation", imc_zeta=0.1))


def test_a_sweep_holds_the_tracking_laws_model_at_nominal_and_measures_the_targets(tmp_path):
    """With the design at nominal the law keeps the nominal beam model while the sample's mold mass moves: the
    −10 % sample is the case's model-error run (same error), and every sample meets the targets."""
    from moldosc.sweeps import space_of, sweep

    plant = load_preset(CASE)
    result = sweep(plant, space_of(plant, grids=["beam.mold_mass=-10%:+10%:3"]), metrics=["waveform"],
                   scheduler="serial", out=tmp_path / "t.parquet")
    rows = result.frame().sort_values("beam.mold_mass")
    assert list(rows["status"]) == ["ok"] * 3
    assert (rows["waveform_rms"] <= 0.005).all() and (rows["negative_strip_error"].abs() <= 0.01).all()
    lighter = run_waveform_case(plant).model_error[1].summary.waveform_error.rms
    assert rows["waveform_rms"].iloc[0] == pytest.approx(lighter, rel=0.02)
