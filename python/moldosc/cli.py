"""The ``moldosc`` command: parses arguments, calls the library, prints.

No physics here. Every error a user can cause ends in one line on stderr and
exit status 2 (argparse's own convention for bad arguments).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import NoReturn

import numpy as np

from moldosc import analysis
from moldosc.beam import MODEL_NAMES, FdBeam, beam_model
from moldosc.config import PlantConfig, list_presets, load_plant, parameter_table
from moldosc.errors import CORE_ERRORS, ConfigError, MoldoscError
from moldosc.io import FIGURE_SUFFIXES, atomic_dir, atomic_paths, check_output_dir, check_output_path
from moldosc.tables import CONTROLLER_KINDS, EXTERNAL_CONTROLLER, INTEGRATORS

EXIT_USAGE = 2

#: Controller kinds with a law of their own (the external one is `serve --controller external`).
LAW_KINDS = [k for k, (_, _, external) in CONTROLLER_KINDS.items() if not external]

#: Library argument names → the flags that set them, for error messages.
FLAGS = {
    "duration": "--duration",
    "frequency": "--frequency",
    "controller": "--controller",
    "rate_hz": "--rate",
    "watchdog_s": "--watchdog",
    "udp": "--udp",
    "allow_remote": "--allow-remote",
    "out": "--out",
    "param": "--param",
    "target": "--target-resonance / --target-peak-gain",
    "cells": "--n",
    "users": "--users",
    "endpoint": "--opcua",
    "config_file": "--config",
    "override": "--set",
    "sample_rate": "--rate",
    "spec": "--spec",
}


def _message(exc: Exception) -> str:
    """The error in one line; a library argument's key is shown with its flag."""
    text = str(exc)
    key = getattr(exc, "key", None)
    if key in FLAGS:
        return f"{FLAGS[key]}: {text}"
    return text


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def _cells(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 4 <= value <= 20000:
        raise argparse.ArgumentTypeError(f"n = {value}: must be an integer from 4 to 20000")
    return value


def _cell_list(text: str) -> list[int]:
    return [_cells(part) for part in text.split(",") if part.strip()]


def _version() -> str:
    from moldosc import _core

    return _core.__version__


class _Parser(argparse.ArgumentParser):
    """argparse with the project's error form: one line, then where the options are listed."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n  (`{self.prog} --help` lists the options)\n")


def _output(p: argparse.ArgumentParser, flag: str, metavar: str, help: str, *, folder: bool = False,
            suffixes: tuple[str, ...] | None = None, required: bool = False, default: str | None = None) -> None:
    """An output argument; every one is checked before the command starts (:func:`_check_outputs`)."""
    action = p.add_argument(flag, metavar=metavar, help=help, required=required, default=default)
    outputs = list(p.get_default("outputs") or [])
    p.set_defaults(outputs=[*outputs, (action.dest, flag, folder, suffixes)])


def _check_outputs(args) -> None:
    """Refuse unusable output paths before any work (the rule is :mod:`moldosc.io`'s)."""
    # The command's inputs: no output may replace one.
    inputs = {_resolved(getattr(args, name)): flag for name, flag in (("spec", "--spec"), ("config", "--config"),
                                                                      ("file", "the recording"))
              if getattr(args, name, None)}
    seen: dict[Path, str] = {}
    for dest, flag, folder, suffixes in getattr(args, "outputs", []):
        value = getattr(args, dest)
        if value is None:
            continue
        path = check_output_dir(value, flag) if folder else check_output_path(value, flag, suffixes)
        where = _resolved(path)
        for taken, by in ((inputs, "the input"), (seen, "the output")):
            if where in taken:
                raise ConfigError(f"{flag} = {str(value)!r} is {by} {taken[where]} too: give each file its own name")
        seen[where] = flag


def _resolved(path) -> Path:
    return Path(os.path.abspath(os.path.expanduser(os.fspath(path))))


def _plant_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("preset", nargs="?", help="preset name (see `moldosc presets`)")
    _override_arguments(p)


def _override_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="a plant file (may start from a preset with base = ...)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one parameter, e.g. --set beam.mold_mass=2300 (repeatable)")


def _plant(args) -> PlantConfig:
    return load_plant(args.preset, args.config, args.overrides)


def _print_json(data) -> None:
    print(json.dumps(data, indent=2))


def cmd_presets(args) -> None:
    for name in list_presets():
        plant = load_plant(name)
        print(f"{name:16s} {plant.description}")


def cmd_show(args) -> None:
    plant = _plant(args)
    if args.json:
        _print_json(plant.model_dump())
        return
    print(f"{plant.name}: {plant.description}")
    for key, value, unit, meaning in parameter_table(plant):
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key:32s} {shown:>14s} {unit:10s} {meaning}")
    for c in plant.calibration:
        print(f"  calibrated: {c.param} for {c.describe()} ({c.model})")


def cmd_freqresp(args) -> None:
    plant = _plant(args)
    model = beam_model(plant, args.model, args.n)
    fr = analysis.frequency_response(model, args.fmin, args.fmax, args.points)
    if args.plot:
        from moldosc.plotting import frequency_response_plot, save_figure

        save_figure(frequency_response_plot([fr], f"{plant.name}: x_m / x_p ({model.label})"), args.plot)
    if args.json:
        _print_json(fr.to_dict())
        return
    print(f"{plant.name}, {model.label}: {len(fr.frequency_hz)} points from {args.fmin:g} to {args.fmax:g} Hz")
    for p in fr.peaks:
        print(f"  peak {p.frequency_hz:12.6f} Hz  gain {p.gain:10.4f}")
    if not fr.peaks:
        print("  no local maximum of |H| in the range")


#: Exit status of an analysis whose answer is "no" (an unstable model, a violated condition),
#: so that scripts can branch on it; 2 stays the status of bad input.
EXIT_NEGATIVE = 1


def cmd_modes(args) -> int:
    plant = _plant(args)
    model = args.model or plant.discretization.model
    if model == "analytic":
        raise MoldoscError("model = 'analytic': modes are computed for a finite-difference model (fd, fd-collocated)")
    beam = FdBeam(plant.beam, args.n or plant.discretization.n, model)
    result = analysis.modes(beam)
    verdict = 0 if result.stable else EXIT_NEGATIVE
    if args.json:
        _print_json(result.to_dict())
        return verdict
    print(f"{plant.name}, {beam.label}: {len(result.modes)} modes, max Re λ = {result.max_real_eig:.4g} 1/s "
          f"({'stable' if result.stable else 'UNSTABLE'})")
    shown = result.modes if args.all else result.modes[:12]
    for m in shown:
        print(f"  {m.frequency_hz:14.4f} Hz  damped {m.damped_frequency_hz:14.4f} Hz  ζ = {m.damping_ratio:.4e}")
    if len(shown) < len(result.modes):
        print(f"  … {len(result.modes) - len(shown)} more (--all)")
    return verdict


def cmd_discretization(args) -> int:
    plant = _plant(args)
    study = analysis.discretization_study(plant, args.n, args.model)
    verdict = EXIT_NEGATIVE if study.unstable_n else 0
    if args.plot:
        from moldosc.plotting import discretization_plot, save_figure

        save_figure(discretization_plot([study], f"{plant.name}: {args.model}"), args.plot)
    if args.json:
        _print_json(study.to_dict())
        return verdict
    print(f"{plant.name}, {args.model}; analytic resonance {study.analytic_resonance_hz:.6f} Hz, "
          f"damped natural {study.analytic_damped_natural_hz:.6f} Hz")
    print(f"  {'n':>5s} {'max Re λ':>12s} {'stable':>7s} {'damped [Hz]':>12s} {'/analytic':>10s} "
          f"{'resonance':>12s} {'/analytic':>10s} {'time [s]':>9s}")
    for r in study.rows:
        print(f"  {r.n:5d} {r.max_real_eig:12.4g} {'yes' if r.stable else 'NO':>7s} {r.damped_natural_hz:12.5f} "
              f"{r.normalized_damped_natural:10.6f} {r.resonance_hz:12.5f} {r.normalized_resonance:10.6f} "
              f"{r.seconds:9.2f}")
    if study.unstable_n:
        print(f"  unstable for n = {', '.join(map(str, study.unstable_n))}: the one-sided boundary stencils of "
              "fd-collocated make its stiffness non-symmetric (docs/beam.md); use --model fd")
    return verdict


def cmd_tune(args) -> None:
    plant = _plant(args)
    result = analysis.tune(
        plant,
        args.param,
        target_resonance_hz=args.target_resonance,
        target_peak_gain=args.target_peak_gain,
        model=args.model,
        n=args.n,
    )
    if args.json:
        _print_json(result.to_dict())
        return
    unit = analysis.TUNABLE[result.param]
    what = "resonance" if result.quantity == "resonance_hz" else "peak gain"
    print(f"{plant.name}, {result.model}: {result.param} = {result.value:.10g} {unit} gives {what} "
          f"{result.achieved:.8g} (target {result.target:g})")


def _frequency_list(text: str) -> list[float]:
    values = [_positive_float(part) for part in text.split(",") if part.strip()]
    if not values:
        raise argparse.ArgumentTypeError("give at least one frequency, e.g. 9.2 or 8.7,13.05")
    return values


def _simulate_overrides(args) -> list[str]:
    """The `simulate` flags as `--set` overrides of the plant's sections."""
    op = {
        "reference_amplitude": args.ref_amplitude,
        "reference_frequency": args.ref_frequency,
        "gain": args.gain,
        "controller": args.controller,
        "imc_zeta": args.imc_zeta,
        "imc_topology": args.imc_topology,
        "imc_fundamental": True if args.imc_fundamental else None,
        "control_rate": args.rate,
        "match_resonance": args.match_resonance,
        "timing": args.timing,
        "start": args.start,
        "casting_speed": args.casting_speed,
        "integrator": args.integrator,
    }
    if args.imc_frequencies is not None:
        if args.controller == "p":
            raise ConfigError("--imc-frequencies with --controller p: the P controller has no filters; give "
                              "--controller imc or leave the frequencies out")
        op["imc_frequencies"] = args.imc_frequencies
        if args.controller is None:
            # Naming filter frequencies asks for the filter.
            op["controller"] = "imc"
    if args.no_match_resonance:
        op["match_resonance"] = False
    out = [f"operation.{k}={json.dumps(v)}" for k, v in op.items() if v is not None]
    if args.n is not None:
        out.append(f"discretization.n={args.n}")
    if args.model is not None:
        out.append(f"discretization.model={json.dumps(args.model)}")
    return out


def _print_summary(result, summary) -> None:
    plant, op = result.config, result.config.operation
    print(f"{plant.name}: {result.label}, {plant.discretization.model} n={plant.discretization.n}, "
          f"reference {op.reference_amplitude * 1e3:g} mm at {op.reference_frequency:g} Hz, "
          f"{op.timing} control at {op.control_rate:g} Hz")
    if result.matching is not None:
        print(f"  mold mass matched to {result.matching.value:.6g} kg for a {result.matching.target:g} Hz resonance")
    print(f"  simulated {result.duration_s:.4g} s in {result.wall_s:.3g} s wall "
          f"({result.duration_s / result.wall_s:.3g}× real time; {result.integrator}, "
          f"{result.substeps} substeps per sample)")
    if result.design is not None:
        for st in result.design.stages:
            t = st.check.t_model
            print(f"  filter {st.frequency_hz:g} Hz: T = {t.real:.4f} {t.imag:+.4f}j of the loop it joins, "
                  f"φ = {st.phase_deg:.1f}°, exact pole {st.pole_near.real:.3f} {st.pole_near.imag:+.3f}j 1/s")
    w0, w1 = summary.piston.position.window_s
    print(f"  last {summary.periods} periods ({w0:.3f}–{w1:.3f} s); settled: {'yes' if summary.settled else 'NO'}")
    print(f"  {'order':>5s} {'f [Hz]':>8s} {'piston [mm]':>12s} {'mold [mm]':>12s} {'mold/piston':>12s}")
    for hp, hm, amp in zip(summary.piston.position.harmonics, summary.mold.position.harmonics,
                           summary.amplification()):
        ratio = f"{amp['ratio']:12.3f}" if amp["ratio"] is not None else f"{'-':>12s}"
        print(f"  {hp.order:5d} {hp.frequency_hz:8.3f} {hp.amplitude * 1e3:12.5f} {hm.amplitude * 1e3:12.5f} {ratio}")
    for name, s in (("piston", summary.piston), ("mold", summary.mold)):
        print(f"  {name:6s} mean {s.position.mean * 1e3:+9.4f} mm   THD position {s.position.thd * 100:7.3f} %   "
              f"velocity {s.velocity.thd * 100:7.3f} %")
    if summary.pressures_mean_pa:
        print(f"  mean pressures P_A {summary.pressures_mean_pa['A'] / 1e6:.4f} MPa, "
              f"P_B {summary.pressures_mean_pa['B'] / 1e6:.4f} MPa")
    c = summary.casting.to_dict()
    print(f"  casting at {c['casting_speed_m_s'] * 60:g} m/min: t_N {c['negative_strip_time_s'] * 1e3:.2f} ms "
          f"(spread {c['negative_strip_time_spread_s'] * 1e3:.3f} ms over {c['cycles']} cycles), "
          f"t_P {c['positive_strip_time_s'] * 1e3:.2f} ms, NSR {c['negative_strip_ratio']:.3f}, "
          f"mark pitch {c['mark_pitch_m'] * 1e3:.3f} mm, split cycles {c['split_cycles']}")


def _write_results(result, summary: dict, h5: str | None, table: str | None) -> None:
    """Both outputs or neither (a failing second one takes the first with it)."""
    wanted = [(p, w) for p, w in ((h5, lambda t: result.to_hdf5(t, summary)), (table, result.to_csv)) if p]
    with atomic_paths([p for p, _ in wanted]) as temporaries:
        for tmp, (_, write) in zip(temporaries, wanted):
            write(tmp)


def cmd_simulate(args) -> None:
    from moldosc.analysis.summary import summarize_run

    if args.write_spec and (args.out or args.csv):
        raise ConfigError("--write-spec writes the spec and stops: it runs nothing for --out / --csv to hold")
    if args.spec is not None:
        from moldosc.engine import read_spec, runnable
        from moldosc.simulate import simulate_spec

        if args.preset or args.config or args.overrides or _simulate_overrides(args):
            raise ConfigError("--spec runs the file as written: give no preset, --config, --set or simulate flags "
                              "with it (only --duration, which replaces the spec's duration)")
        spec = read_spec(args.spec)
        if args.duration is not None:
            spec = spec.with_duration(args.duration)
        if args.write_spec:
            runnable(spec)
            spec.write(args.write_spec)
            print(f"spec written to {args.write_spec} (digest {spec.digest})")
            return
        result = simulate_spec(spec)
    else:
        from moldosc.engine import runnable
        from moldosc.prepare import prepare
        from moldosc.simulate import simulate_prepared

        plant = load_plant(args.preset, args.config, args.overrides + _simulate_overrides(args))
        prepared = prepare(plant, duration=args.duration)
        if args.write_spec:
            runnable(prepared.spec)
            prepared.spec.write(args.write_spec)
            print(f"spec written to {args.write_spec} (digest {prepared.spec.digest}); "
                  f"`moldosc simulate --spec {args.write_spec}` runs it")
            return
        result = simulate_prepared(prepared)
    summary = summarize_run(result)
    data = summary.to_dict()
    _write_results(result, data, args.out, args.csv)
    if args.json:
        _print_json(data)
    else:
        _print_summary(result, summary)
        for path in filter(None, (args.out, args.csv)):
            print(f"  signals written to {path}")


def cmd_bench(args) -> None:
    from moldosc.benchmarks import run_bench

    if args.fmu:
        from moldosc.benchmarks.fmu import fmu_step_cost

        costs = fmu_step_cost()
        if args.json:
            _print_json([c.__dict__ | {"realtime_factor": c.realtime_factor} for c in costs])
            return
        print(f"{'FMU controller':14s} {'steps':>6s} {'median [µs]':>12s} {'99.9 % [µs]':>12s} {'worst [µs]':>11s} "
              f"{'× real time':>12s} {'core step [µs]':>15s}")
        for cost in costs:
            print(f"{cost.controller:14s} {cost.steps:6d} {cost.median_us:12.2f} {cost.p999_us:12.2f} "
                  f"{cost.worst_us:11.1f} {cost.realtime_factor:12.1f} {cost.core_median_us:15.3f}")
        print("one step = fmi2SetReal + fmi2DoStep(0.5 ms) + fmi2GetReal through FMPy (ctypes); core step = "
              "Simulation.step inside Rust")
        return

    quiet = (lambda _msg: None) if args.json else (lambda msg: print(f"  … {msg}", file=sys.stderr))
    result = run_bench(quick=args.quick, repeat=args.repeat, progress=quiet)
    if args.json:
        _print_json(result.to_dict())
        return
    print(f"{'solver':12s} {'n':>4s} {'sim [s]':>8s} {'wall [s]':>9s} {'× real time':>12s} {'max|Δx_m| [m]':>14s} "
          f"{'max|Δx_p| [m]':>14s} {'peak MB':>8s} {'set-up [s]':>10s}  note")
    for r in result.rows:
        err = lambda v: f"{v:14.2e}" if v is not None else f"{'-':>14s}"  # noqa: E731
        print(f"{r.solver:12s} {r.n:4d} {r.simulated_s:8.3g} {r.wall_s:9.4f} {r.realtime_factor:12.1f} "
              f"{err(r.max_err_xm_m)} {err(r.max_err_xp_m)} {r.peak_mem_mb:8.0f} {r.setup_s:10.4f}  {r.note}")
    c = result.reference_check
    if c:
        print(f"reference for n > 35 (modal-etd2, fine) vs rk4 at n = 35: max|Δx_m| {c['max_diff_xm_m']:.2e} m, "
              f"max|Δx_p| {c['max_diff_xp_m']:.2e} m")
    print(f"one 2 kHz control step (modal-etd2, n = 35, {result.step_count} steps): "
          f"worst {result.worst_step_us:.1f} µs, 99.9 % {result.p999_step_us:.2f} µs")


def cmd_condition(args) -> int:
    from moldosc.checks import loop_condition

    plant, check = loop_condition(_plant(args), args.frequency, args.loop, simulate=not args.no_simulate,
                                  probe_amplitude=args.probe_amplitude)
    verdict = 0 if check.satisfied else EXIT_NEGATIVE
    if args.json:
        _print_json(check.to_dict())
        return verdict
    op = plant.operation
    print(f"{plant.name}: closed-loop response T = x_p/r at {args.frequency:g} Hz of the loop {check.loop}, "
          f"reference {1e3 * op.reference_amplitude:g} mm at {op.reference_frequency:g} Hz, "
          f"{op.control_rate:g} Hz discrete control")
    rows = [("model, linearised along the orbit", check.t_model),
            ("model, linearised at rest", check.t_rest)]
    if check.probe is not None:
        rows.append((f"simulation, probe {1e6 * check.probe.amplitude:g} µm", check.probe.t))
    for label, t in rows:
        print(f"  {label:36s} T = {t.real:+.4f} {t.imag:+.4f}j   |T| = {abs(t):.4f}   "
              f"arg T = {np.degrees(np.angle(t)):+7.2f}°   Re T = {t.real:+.4f}")
    if check.probe is not None and check.probe.a is not None:
        print(f"  {'probe-phase-sensitive part A':36s} |A| = {abs(check.probe.a):.4f} (stable needs |A| < |T|)")
    print(f"  verdict: technical condition {'SATISFIED' if check.satisfied else 'VIOLATED'}: "
          f"{check.explanation()}")
    return verdict


def cmd_diagnose(args) -> None:
    from moldosc.analysis.diagnosis import diagnose_signals
    from moldosc.recordings import is_acceleration, read_recording, sample_times

    if args.mold and args.mold_acceleration:
        raise ConfigError("--mold and --mold-acceleration: the mold is one signal; give its position or its "
                          "acceleration, not both")
    if (args.config or args.overrides) and not args.preset:
        raise ConfigError("--config / --set modify the --preset model the condition is checked with: give --preset")
    rec = read_recording(args.file)
    piston = rec.get(args.piston, "piston position")
    if args.mold_acceleration:
        mold, acceleration = rec.get(args.mold_acceleration, "mold acceleration"), True
    else:
        column = args.mold or "mold"
        mold = rec.get(column, "mold position")
        acceleration = is_acceleration(rec.unit(column))
    reference = rec.get(args.reference, "reference") if args.reference else (
        rec.get("reference", "reference") if rec.has("reference") else None)
    t = sample_times(rec, args.rate, piston.size)
    d = diagnose_signals(t, piston, mold, mold_is_acceleration=acceleration, reference=reference,
                         orders=args.orders, source=str(args.file))
    conditions = []
    if args.preset:
        from moldosc.checks import diagnosis_conditions

        model = load_plant(args.preset, args.config, args.overrides)
        conditions = [c.to_dict() for c in diagnosis_conditions(d, model)]
    result = d.to_dict() | {"condition": conditions}
    if args.out:
        from moldosc.reports.diagnosis import write_diagnosis

        with atomic_dir(args.out) as work:
            write_diagnosis(d, result, work, Path(args.file).name)
    if args.json:
        _print_json(result)
        return
    print(f"{args.file}: f₀ = {d.fundamental_hz:.5f} Hz, {d.periods} whole periods ({d.window_s[0]:.3f}–"
          f"{d.window_s[1]:.3f} s), {d.sample_rate_hz:.6g} Hz sampling, {100 * d.missing_fraction:.2f} % samples "
          f"missing; mold from its {d.mold_from}")
    print(f"  {'order':>5s} {'f [Hz]':>9s} {'piston [mm]':>12s} {'mold [mm]':>12s} {'mold/piston':>12s}")
    for hp, hm, (_, _, ratio) in zip(d.piston.harmonics, d.mold.harmonics, d.amplification):
        mark = "  ← resonance" if hp.order in d.resonant_orders else ""
        print(f"  {hp.order:5d} {hp.frequency_hz:9.4f} {1e3 * hp.amplitude:12.5f} {1e3 * hm.amplitude:12.5f} "
              f"{ratio:12.3f}{mark}")
    print(f"  velocity THD: piston {100 * d.velocity_thd['piston']:.2f} %, mold {100 * d.velocity_thd['mold']:.2f} %")
    if d.resonance_excited:
        print("  a resonance is being excited: " + ", ".join(
            f"harmonic {k} ({d.amplification[k - 1][1]:.3f} Hz) reaches the mold amplified "
            f"{d.amplification[k - 1][2]:.1f}× (fundamental: {d.amplification[0][2]:.2f}×)" for k in d.resonant_orders))
    else:
        print("  no harmonic is amplified beyond the lever's ratio: no resonance excited")
    if d.free_line:
        print(f"  free (non-harmonic) line in the mold: {d.free_line[0]:.3f} Hz, {1e3 * d.free_line[1]:.5f} mm "
              "(a lightly damped mode ringing)")
    print("  recommended filter frequencies: " + (", ".join(f"{f:.4g} Hz" for f in d.recommended_hz) or "none"))
    if d.reference_t is not None:
        print(f"  T = x_p/r at f₀ from the data: {d.reference_t.real:.4f} {d.reference_t.imag:+.4f}j "
              "(the recorded reference has no content at the harmonics, so T there needs --preset)")
    for c in conditions:
        t_sim = complex(*c["T_sim"])
        print(f"  condition at {c['frequency_hz']:.4g} Hz (model {args.preset}): T = {t_sim.real:.4f} "
              f"{t_sim.imag:+.4f}j, {'satisfied' if c['satisfied'] else 'VIOLATED'}")
    if not conditions:
        print("  condition check: give --preset NAME to check it with a model at the recording's frequency")
    if args.out:
        print(f"  figures and diagnosis.json written to {args.out}")


def cmd_fmu_export(args) -> None:
    from moldosc.fmu import export_fmu

    overrides = list(args.overrides) + ([f"discretization.n={args.n}"] if args.n is not None else [])
    plant = load_plant(args.preset, args.config, overrides)
    result = export_fmu(plant, args.controller, args.out)
    print(f"{result.path}: FMI 2.0 co-simulation FMU of {plant.name} (controller {result.controller}, "
          f"model identifier {result.model_identifier}, GUID {result.guid})")


def cmd_serve(args) -> None:
    import time as _time

    from moldosc.serve.server import status_line
    from moldosc.serve.testbed import open_testbed

    plant = _plant(args)
    options = None
    if args.opcua:
        from moldosc.serve.opcua import OpcUaOptions, load_users

        cert_dir = Path(args.cert_dir or ".moldosc-opcua")
        options = OpcUaOptions(endpoint=args.opcua, users=load_users(args.users), cert_dir=cert_dir,
                               allow_anonymous=args.allow_anonymous, allow_insecure=args.allow_insecure,
                               allow_remote=args.allow_remote)
        for flag, on in (("--allow-anonymous", args.allow_anonymous), ("--allow-insecure", args.allow_insecure)):
            if on:
                print(f"WARNING: {flag}: the OPC UA server accepts "
                      + ("anonymous clients" if flag == "--allow-anonymous" else "unencrypted, unsigned connections"),
                      file=sys.stderr)
    testbed = open_testbed(plant, args.controller, args.rate, args.udp, args.watchdog, record=args.record is not None,
                           allow_remote=args.allow_remote, opcua=options)
    session, opcua = testbed.session, testbed.opcua
    udp = session.realtime.udp_address
    print(f"serving {plant.name} ({args.controller} controller) at {args.rate:g} Hz"
          + (f"; UDP fast path on {udp}" if udp else "") + (f"; OPC UA on {args.opcua}" if opcua else "")
          + "; Ctrl-C stops", flush=True)
    stop_at = None if args.duration is None else _time.monotonic() + args.duration
    try:
        while stop_at is None or _time.monotonic() < stop_at:
            _time.sleep(min(1.0, max(0.0, stop_at - _time.monotonic())) if stop_at else 1.0)
            status = session.status()
            print("  " + status_line(status), flush=True)
            if status["error"]:
                print(f"  stopped: {status['error']}", flush=True)
                break
    except KeyboardInterrupt:
        pass
    status = testbed.stop()
    if args.record is not None:
        session.write_recording(args.record, status)
        print(f"  recording written to {args.record}")
    if args.json:
        _print_json(status)


def cmd_reproduce(args) -> None:
    from moldosc.reports import case_report

    plant = load_plant(args.case, args.config, args.overrides)
    out = Path(args.out or f"reports/{plant.name}")
    check_output_dir(out, "--out")
    # Built aside and moved in when complete: a failure leaves no half report.
    with atomic_dir(out) as work:
        report = case_report(plant, work)
    print(f"report written to {out / report.markdown.name} (figures and summary.json beside it)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="moldosc", description="Software testbed for mold oscillation systems.")
    parser.add_argument("--version", action="version", version=f"moldosc {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("presets", help="list the shipped plants")
    p.set_defaults(func=cmd_presets)

    p = sub.add_parser("show", help="print every parameter of a plant with its unit")
    _plant_arguments(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("freqresp", help="frequency response x_m/x_p and its peaks")
    _plant_arguments(p)
    p.add_argument("--model", choices=MODEL_NAMES, default="analytic")
    p.add_argument("--n", type=_cells, help="cells per half beam (fd models)")
    p.add_argument("--fmin", type=_positive_float, default=0.5, help="Hz (default 0.5)")
    p.add_argument("--fmax", type=_positive_float, default=50.0, help="Hz (default 50)")
    p.add_argument("--points", type=int, default=2000, help="log-spaced points (default 2000)")
    p.add_argument("--json", action="store_true")
    _output(p, "--plot", "FILE.png", "write the figure (.png, .pdf, .svg)", suffixes=FIGURE_SUFFIXES)
    p.set_defaults(func=cmd_freqresp)

    p = sub.add_parser("modes", help="eigenfrequencies and damping of the discretized beam (piston end held)")
    _plant_arguments(p)
    p.add_argument("--model", choices=[m for m in MODEL_NAMES if m != "analytic"])
    p.add_argument("--n", type=_cells)
    p.add_argument("--all", action="store_true", help="print every mode")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("discretization", help="stability, resonance and runtime against n")
    _plant_arguments(p)
    p.add_argument("--n", type=_cell_list, required=True, metavar="N1,N2,...")
    p.add_argument("--model", choices=[m for m in MODEL_NAMES if m != "analytic"], default="fd")
    p.add_argument("--json", action="store_true")
    _output(p, "--plot", "FILE.png", "write the figure (.png, .pdf, .svg)", suffixes=FIGURE_SUFFIXES)
    p.set_defaults(func=cmd_discretization)

    p = sub.add_parser("tune", help="match one parameter to a target resonance or peak gain")
    _plant_arguments(p)
    p.add_argument("--param", choices=list(analysis.TUNABLE), required=True)
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--target-resonance", type=_positive_float, metavar="HZ")
    target.add_argument("--target-peak-gain", type=_positive_float, metavar="G")
    p.add_argument("--model", choices=MODEL_NAMES, default="analytic")
    p.add_argument("--n", type=_cells)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("simulate", help="simulate the plant under P or P + internal-model control")
    _plant_arguments(p)
    p.add_argument("--duration", type=_positive_float, metavar="S",
                   help="simulated seconds (default: 6 time constants of the slowest excited beam mode "
                        "+ 20 reference periods)")
    p.add_argument("--ref-amplitude", type=_positive_float, metavar="M", help="reference amplitude [m]")
    p.add_argument("--ref-frequency", type=_positive_float, metavar="HZ", help="reference frequency [Hz]")
    p.add_argument("--gain", type=_positive_float, metavar="K", help="P gain [m spool / m error]")
    p.add_argument("--controller", choices=LAW_KINDS)
    p.add_argument("--imc-frequencies", type=_frequency_list, metavar="HZ,...",
                   help="filter frequencies [Hz] (implies --controller imc)")
    p.add_argument("--imc-zeta", type=_positive_float, metavar="Z", help="filter damping ζ")
    p.add_argument("--imc-topology", choices=["plain", "modified"],
                   help="plain: the sources' filter; modified: phase-compensated by arg T(jω) (SPEC §5.3)")
    p.add_argument("--imc-fundamental", action="store_true",
                   help="add an internal model at the reference frequency (exact tracking)")
    p.add_argument("--rate", type=_positive_float, metavar="HZ", help="controller sample rate [Hz]")
    p.add_argument("--timing", choices=["discrete", "continuous"])
    match = p.add_mutually_exclusive_group()
    match.add_argument("--match-resonance", type=_positive_float, metavar="HZ",
                       help="tune the mold mass so the discretized beam resonates at HZ")
    match.add_argument("--no-match-resonance", action="store_true", help="keep the preset's mold mass")
    p.add_argument("--n", type=_cells, help="cells per half beam")
    p.add_argument("--model", choices=[m for m in MODEL_NAMES if m != "analytic"])
    p.add_argument("--start", choices=["equilibrium", "pressures"],
                   help="static equilibrium (default) or servo.initial_pressure in both chambers")
    p.add_argument("--casting-speed", type=_positive_float, metavar="M_S", help="casting speed [m/s]")
    p.add_argument("--integrator", choices=INTEGRATORS)
    _output(p, "--out", "FILE.h5", "write every signal, the spec and the configuration (HDF5)",
            suffixes=(".h5", ".hdf5"))
    _output(p, "--csv", "FILE.csv", "write every signal as CSV", suffixes=(".csv",))
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--spec", metavar="FILE", help="run a run specification as written (a --write-spec JSON file, "
                                                  "or a simulate --out / serve --record HDF5 file); --duration "
                                                  "replaces its duration")
    _output(p, "--write-spec", "FILE.json",
            "write the prepared run specification (mold mass matched, filters designed) and stop "
            "(no other output)", suffixes=(".json",))
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("condition", help="closed-loop T(jω) and the technical condition Re T > 0 at a frequency")
    _plant_arguments(p)
    p.add_argument("--frequency", type=_positive_float, required=True, metavar="HZ",
                   help="where the filter would go [Hz]")
    p.add_argument("--loop", choices=LAW_KINDS, default="p",
                   help="the loop to check: P alone (default) or P with the plant's designed filters")
    p.add_argument("--probe-amplitude", type=_positive_float, default=1e-5, metavar="M",
                   help="probe amplitude of the simulation [m] (default 1e-5)")
    p.add_argument("--no-simulate", action="store_true", help="model only (no probing simulations)")
    p.add_argument("--json", action="store_true",
                   help='print {"frequency_hz", "T_model", "T_sim", "satisfied", ...}')
    p.set_defaults(func=cmd_condition)

    p = sub.add_parser("diagnose", help="harmonics, amplification, resonance and filter advice from a recording")
    p.add_argument("file", help="recording: .csv (header row), .mat or .h5/.hdf5")
    p.add_argument("--piston", default="piston", metavar="COL", help="piston position column (default: piston)")
    p.add_argument("--mold", metavar="COL", help="mold position column (default: mold)")
    p.add_argument("--mold-acceleration", metavar="COL", help="use a mold acceleration column instead [m/s²]")
    p.add_argument("--reference", metavar="COL", help="reference column (default: 'reference' if present)")
    p.add_argument("--rate", type=_positive_float, metavar="HZ", help="sample rate, if there is no time column")
    p.add_argument("--orders", type=int, default=6, help="harmonics analysed (default 6)")
    p.add_argument("--preset", help="check the technical condition with this model at the recording's frequency")
    _override_arguments(p)
    _output(p, "--out", "DIR", "write spectra.png, diagnosis.png and diagnosis.json", folder=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_diagnose)

    p = sub.add_parser("fmu", help="the plant as an FMI 2.0 co-simulation FMU")
    fmu_sub = p.add_subparsers(dest="fmu_command", required=True, metavar="ACTION")
    e = fmu_sub.add_parser("export", help="write PRESET as FILE.fmu")
    _plant_arguments(e)
    e.add_argument("--controller", choices=list(CONTROLLER_KINDS), default=EXTERNAL_CONTROLLER,
                   help="none: input u drives the valve (default); p / imc: input r, internal controller")
    e.add_argument("--n", type=_cells, help="cells per half beam (spectral: degree)")
    _output(e, "--out", "FILE.fmu", "the FMU to write", suffixes=(".fmu",), required=True)
    e.set_defaults(func=cmd_fmu_export)

    p = sub.add_parser("serve", help="the plant in real time, for a production controller (UDP fast path)")
    _plant_arguments(p)
    p.add_argument("--controller", choices=["external", *LAW_KINDS], default="external",
                   help="external: the valve command comes from the connected controller (default)")
    p.add_argument("--rate", type=_positive_float, default=1000.0, metavar="HZ", help="step rate (default 1000)")
    p.add_argument("--udp", metavar="HOST:PORT", help="listen for command packets (loopback unless --allow-remote)")
    p.add_argument("--opcua", metavar="ENDPOINT", help="serve OPC UA, e.g. opc.tcp://127.0.0.1:4840/moldosc/")
    p.add_argument("--users", metavar="FILE", help="OPC UA users, user:password per line (else $MOLDOSC_OPCUA_USERS)")
    _output(p, "--cert-dir", "DIR", "where the server's certificate is created on first start (default "
            ".moldosc-opcua)", folder=True)
    p.add_argument("--allow-anonymous", action="store_true", help="OPC UA: accept anonymous clients (warns)")
    p.add_argument("--allow-insecure", action="store_true", help="OPC UA: offer the None security policy (warns)")
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback --udp / --opcua addresses")
    p.add_argument("--watchdog", type=_positive_float, default=0.02, metavar="S",
                   help="external mode: silence after which the valve goes to its safe position (default 0.02)")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="stop after S seconds of wall time")
    _output(p, "--record", "FILE.h5", "write every step to HDF5 when stopped", suffixes=(".h5", ".hdf5"))
    p.add_argument("--json", action="store_true", help="print the final status as JSON")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("bench", help="speed and accuracy of the integrators and their peers (prints a table)")
    p.add_argument("--quick", action="store_true", help="2 s simulated, fewer configurations (under a minute)")
    p.add_argument("--repeat", type=int, default=3, help="runs per moldosc configuration (median; default 3)")
    p.add_argument("--fmu", action="store_true", help="instead: the cost of one FMU step through FMPy")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("reproduce", help="reproduce a case of the sources and write its report")
    p.add_argument("case", choices=["nucor-testbed", "nucor-caster", "severstal"])
    _output(p, "--out", "DIR", "output folder (default reports/CASE)", folder=True)
    _override_arguments(p)
    p.set_defaults(func=cmd_reproduce)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_outputs(args)
        code = args.func(args)
    except (MoldoscError, *CORE_ERRORS) as exc:
        print(f"moldosc {args.command}: error: {_message(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        print(f"moldosc {args.command}: interrupted", file=sys.stderr)
        return 130
    return code or 0


if __name__ == "__main__":
    sys.exit(main())
