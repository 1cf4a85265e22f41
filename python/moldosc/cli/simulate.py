"""Commands that run the closed loop: simulate and condition."""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np

from moldosc.beam import MODEL_NAMES
from moldosc.cli.common import (
    CELLS_HELP,
    EXIT_NEGATIVE,
    LAW_KINDS,
    cells,
    frequency_list,
    output_argument,
    plant_arguments,
    plant_of,
    positive_float,
    print_json,
    refuse_set_of_flag_keys,
    say,
    stdout_taken,
    write_outputs,
)
from moldosc.config import load_plant
from moldosc.errors import ConfigError
from moldosc.io import is_stdout
from moldosc.tables import INTEGRATORS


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
    filter_options = [flag for flag, given in (("--imc-frequencies", args.imc_frequencies is not None),
                                                ("--imc-zeta", args.imc_zeta is not None),
                                                ("--imc-topology", args.imc_topology is not None),
                                                ("--imc-fundamental", args.imc_fundamental)) if given]
    if filter_options:
        if args.controller == "p":
            raise ConfigError(f"{filter_options[0]} with --controller p: the P controller has no filters; give "
                              "--controller imc or leave the filter options out")
        if args.controller is None:
            # Setting up the filter asks for it.
            op["controller"] = "imc"
    if args.imc_frequencies is not None:
        op["imc_frequencies"] = args.imc_frequencies
    if args.no_match_resonance:
        op["match_resonance"] = False
    out = [f"operation.{k}={json.dumps(v)}" for k, v in op.items() if v is not None]
    if args.n is not None:
        out.append(f"discretization.n={args.n}")
    if args.model is not None:
        out.append(f"discretization.model={json.dumps(args.model)}")
    return out

def _print_summary(result, summary) -> None:
    from moldosc.analysis.summary import FOLLOWS_WELL

    plant, op = result.config, result.config.operation
    print(f"{plant.name}: {result.label}, {plant.discretization.model} n={plant.discretization.n}, "
          f"reference {op.reference_amplitude * 1e3:g} mm at {op.reference_frequency:g} Hz, "
          f"{_waveform_words(op.waveform)}, {op.timing} control at {op.control_rate:g} Hz")
    if result.matching is not None:
        print(f"  mold mass matched to {result.matching.value:.6g} kg for a {result.matching.target:g} Hz resonance")
    print(f"  simulated {result.duration_s:.4g} s in {result.wall_s:.3g} s wall "
          f"({result.duration_s / result.wall_s:.3g}× real time; {result.integrator}, "
          f"{result.substeps} substeps per sample)")
    if result.design is not None:
        for st in result.design.stages:
            t = st.check.t_model
            print(f"  filter {st.frequency_hz:g} Hz: T = x_p/r = {t.real:.4g} {t.imag:+.4g}j of the loop it joins, "
                  f"φ = {st.phase_deg:.1f}°, exact pole {st.pole_near.real:.3f} {st.pole_near.imag:+.3f}j 1/s")
    w0, w1 = summary.piston.position.window_s
    print(f"  last {summary.periods} periods ({w0:.3f}–{w1:.3f} s); settled: {'yes' if summary.settled else 'NO'}")
    if not summary.oscillating:
        print(f"  no oscillation: {summary.stillness}; distortion and mold/piston ratios are not defined")
    elif summary.following is not None and summary.following < FOLLOWS_WELL:
        why = ("the piston rests on its end stops" if summary.end_stop_s and summary.end_stop_s[1] > 0
               else "the valve saturates" if summary.spool_limit_s and summary.spool_limit_s[1] > 0
               else "a slow loop")
        print(f"  the piston's fundamental is {summary.following:.3g} of the reference amplitude: the loop does not "
              f"follow the reference ({why}); the figures describe the motion it makes")
    reach = "" if summary.following is None or summary.reference_amplitude is None else (
        f"; the piston's fundamental is {1e3 * summary.following * summary.reference_amplitude:.4g} mm of the "
        f"{1e3 * summary.reference_amplitude:.4g} mm asked")
    if summary.end_stop_s and summary.end_stop_s[0] > 0:
        run, window = summary.end_stop_s
        print(f"  the piston was on an end stop for {run:.4g} s of the run ({window:.4g} s of the last "
              f"{summary.periods} periods): the stops limit the stroke{reach}")
    if summary.spool_limit_s and summary.spool_limit_s[0] > 0:
        run, window = summary.spool_limit_s
        share = window / (w1 - w0) if w1 > w0 else 0.0
        print(f"  the spool was at its travel limit servo.spool_limit = {1e3 * result.config.servo.spool_limit:g} mm "
              f"for {run:.4g} s of the run ({window:.4g} s, {100 * share:.3g} % of the last {summary.periods} "
              f"periods): the valve limits the piston's speed{reach}")
    if summary.above_nyquist:
        from moldosc.analysis.harmonics import NYQUIST_FRACTION

        first = summary.above_nyquist[0]
        print(f"  harmonics {first} and above ({first * summary.fundamental_hz:g} Hz on) are above "
              f"{100 * NYQUIST_FRACTION:g} % of the Nyquist frequency {0.5 * result.sample_rate_hz:g} Hz of the "
              f"{result.sample_rate_hz:g} Hz record: not analysed")
    print(f"  {'order':>5s} {'f [Hz]':>8s} {'piston [mm]':>12s} {'mold [mm]':>12s} {'mold/piston':>12s}")
    for hp, hm, amp in zip(summary.piston.position.harmonics, summary.mold.position.harmonics,
                           summary.amplification()):
        ratio = f"{amp['ratio']:12.3f}" if amp["ratio"] is not None else f"{'-':>12s}"
        print(f"  {hp.order:5d} {hp.frequency_hz:8.3f} {hp.amplitude * 1e3:12.5f} {hm.amplitude * 1e3:12.5f} {ratio}")
    # A THD of the orders below the record's Nyquist frequency only is a partial one, and says so.
    last = summary.above_nyquist[0] - 1 if summary.above_nyquist else None
    partial = "" if last is None else " (order 2 only)" if last == 2 else f" (orders 2–{last} only)"
    for name, s in (("piston", summary.piston), ("mold", summary.mold)):
        thd = (f"THD{partial} position {s.position.thd * 100:7.3f} %   velocity {s.velocity.thd * 100:7.3f} %"
               if summary.distortion_defined else "THD -")
        print(f"  {name:6s} mean {s.position.mean * 1e3:+9.4f} mm   {thd}")
    if summary.pressures_mean_pa:
        print(f"  mean pressures P_A {summary.pressures_mean_pa['A'] / 1e6:.4f} MPa, "
              f"P_B {summary.pressures_mean_pa['B'] / 1e6:.4f} MPa")
    c = summary.casting.to_dict()
    print(f"  casting at {c['casting_speed_m_s'] * 60:g} m/min: t_N {c['negative_strip_time_s'] * 1e3:.2f} ms "
          f"(spread {c['negative_strip_time_spread_s'] * 1e3:.3f} ms over {c['cycles']} cycles), "
          f"t_P {c['positive_strip_time_s'] * 1e3:.2f} ms, NSR (t_N·f) {c['negative_strip_ratio']:.3f}, "
          f"mark pitch {c['mark_pitch_m'] * 1e3:.3f} mm, split cycles {c['split_cycles']}")
    print(f"  negative-strip distance {c['negative_strip_distance_m'] * 1e3:.3f} mm, peak mold speed up "
          f"{c['peak_up_velocity_m_s'] * 1e3:.1f} mm/s, down {c['peak_down_velocity_m_s'] * 1e3:.1f} mm/s")
    error, intended = summary.waveform_error, summary.intended
    if error is not None and intended is not None and summary.oscillating:
        tn, tn0 = summary.casting.negative_strip_time, intended.negative_strip_time
        print(f"  mold against the intended H(0)(r − r̄): waveform error RMS {100 * error.rms:.3f} %, max "
              f"{100 * error.peak:.3f} % of the {1e3 * error.stroke_m:.3g} mm stroke; intended t_N {1e3 * tn0:.2f} "
              "ms (actual " + (f"{100 * (tn / tn0 - 1):+.2f} %" if tn0 > 0 else f"{1e3 * tn:.2f} ms")
              + f"), t_P {1e3 * intended.positive_strip_time:.2f} ms, "
              f"negative-strip distance {1e3 * intended.negative_strip_distance:.3f} mm, peak up/down "
              f"{1e3 * intended.peak_up_velocity:.1f}/{1e3 * intended.peak_down_velocity:.1f} mm/s")


def _waveform_words(waveform) -> str:
    if waveform.kind == "skewed":
        return f"skewed waveform α = {waveform.alpha:g}"
    return f"{waveform.kind} waveform"

def write_results(result, summary: dict, h5: str | None, table: str | None,
                  before_stdout: Callable[[], object] | None = None) -> None:
    """Both files or neither (a failing second one takes the first with it); a table ``-`` goes to
    standard output after them (and after ``before_stdout()``)."""
    write_outputs([(h5, lambda t: result.to_hdf5(t, summary)), (table, result.to_csv)], before_stdout)

def cmd_simulate(args) -> None:
    from moldosc.analysis.summary import check_summarizable, summarize_run

    if args.write_spec and (args.out or args.csv or args.json):
        raise ConfigError("--write-spec writes the spec and stops: it runs nothing for --out / --csv / --json to hold")
    if args.spec is not None:
        from moldosc.engine import check_recording_files, read_spec, runnable
        from moldosc.simulate import simulate_spec

        if args.preset or args.config or _simulate_overrides(args):
            raise ConfigError("--spec runs the file as written: give no preset, --config or simulate flags with it "
                              "(only --duration, which replaces the spec's duration, and --set of the plant's keys, "
                              "which change the plant and keep the controller and filters as written)")
        spec = read_spec(args.spec)
        if args.overrides:
            spec = spec.with_plant_changes(args.overrides)
        if args.duration is not None:
            spec = spec.with_duration(args.duration)
        config = spec.config()
        if spec.duration_s is not None and config is not None:
            check_summarizable(spec.duration_s, config)
        if args.write_spec:
            runnable(spec)
            spec.write(args.write_spec)
            print(f"spec written to {args.write_spec} (digest {spec.digest})")
            return
        check_recording_files(spec, args.out, args.csv)
        result = simulate_spec(spec)
    else:
        from moldosc.engine import check_recording_files, runnable
        from moldosc.prepare import check_matched_overrides, prepare
        from moldosc.simulate import simulate_prepared

        plant = load_plant(args.preset, args.config, args.overrides + _simulate_overrides(args))
        check_matched_overrides(plant, args.overrides)
        prepared = prepare(plant, duration=args.duration)
        if prepared.spec.duration_s is not None:
            check_summarizable(prepared.spec.duration_s, prepared.plant)
        if args.write_spec:
            runnable(prepared.spec)
            prepared.spec.write(args.write_spec)
            print(f"spec written to {args.write_spec} (digest {prepared.spec.digest}); "
                  f"`moldosc simulate --spec {args.write_spec}` runs it")
            return
        check_recording_files(prepared.spec, args.out, args.csv)
        result = simulate_prepared(prepared)
    summary = summarize_run(result)
    data = summary.to_dict()
    files = [p for p in (args.out, args.csv) if p and not is_stdout(p)]

    def written() -> None:
        for path in files:
            say(args, f"  signals written to {path}")

    write_results(result, data, args.out, args.csv, before_stdout=written)
    if args.json:
        print_json(data)
    elif not stdout_taken(args):
        _print_summary(result, summary)
        written()

def cmd_condition(args) -> int:
    from moldosc.analysis.condition import PROBE_AMPLITUDE
    from moldosc.checks import loop_condition

    refuse_set_of_flag_keys(args, {"operation.controller": "--loop"})
    if args.no_simulate and args.probe_amplitude is not None:
        raise ConfigError("--probe-amplitude with --no-simulate: the probe is a simulation's; give one or the other")
    probe = PROBE_AMPLITUDE if args.probe_amplitude is None else args.probe_amplitude
    plant, check = loop_condition(plant_of(args), args.frequency, args.loop, simulate=not args.no_simulate,
                                  probe_amplitude=probe)
    verdict = 0 if check.satisfied else EXIT_NEGATIVE
    if args.json:
        print_json(check.to_dict())
        return verdict
    op = plant.operation
    print(f"{plant.name}: closed-loop response T = x_p/r (dimensionless) at {args.frequency:g} Hz of the loop "
          f"{check.loop}, "
          f"reference {1e3 * op.reference_amplitude:g} mm at {op.reference_frequency:g} Hz, "
          f"{op.control_rate:g} Hz discrete control")
    rows = [("model, linearised along the orbit", check.t_model),
            ("model, linearised at rest", check.t_rest)]
    if check.probe is not None:
        rows.append((f"simulation, probe {1e6 * check.probe.amplitude:g} µm", check.probe.t))
    for label, t in rows:
        print(f"  {label:36s} T = {t.real:+.4g} {t.imag:+.4g}j   |T| = {abs(t):.4g}   "
              f"arg T = {np.degrees(np.angle(t)):+7.2f}°   Re T = {t.real:+.4g}")
    if check.probe is not None and check.probe.a is not None:
        print(f"  {'probe-phase-sensitive part A':36s} |A| = {abs(check.probe.a):.4f} (stable needs |A| < |T|)")
    print(f"  verdict: technical condition {'SATISFIED' if check.satisfied else 'VIOLATED'}: "
          f"{check.explanation()}")
    return verdict


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("simulate", help="simulate the plant under P or P + internal-model control")
    plant_arguments(p)
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="simulated seconds (default: 6 time constants of the slowest excited beam mode "
                        "+ 20 reference periods)")
    p.add_argument("--ref-amplitude", type=positive_float, metavar="M", help="reference amplitude [m]")
    p.add_argument("--ref-frequency", type=positive_float, metavar="HZ", help="reference frequency [Hz]")
    p.add_argument("--gain", type=positive_float, metavar="K", help="P gain [m spool / m error]")
    p.add_argument("--controller", choices=LAW_KINDS)
    p.add_argument("--imc-frequencies", type=frequency_list, metavar="HZ,...",
                   help="filter frequencies [Hz] (implies --controller imc)")
    p.add_argument("--imc-zeta", type=positive_float, metavar="Z", help="filter damping ζ")
    p.add_argument("--imc-topology", choices=["plain", "modified"],
                   help="plain: the sources' filter; modified: phase-compensated by arg T(jω) (SPEC §5.3)")
    p.add_argument("--imc-fundamental", action="store_true",
                   help="add an internal model at the reference frequency (exact tracking)")
    p.add_argument("--rate", type=positive_float, metavar="HZ", help="controller sample rate [Hz]")
    p.add_argument("--timing", choices=["discrete", "continuous"])
    match = p.add_mutually_exclusive_group()
    match.add_argument("--match-resonance", type=positive_float, metavar="HZ",
                       help="tune the mold mass so the discretized beam resonates at HZ")
    match.add_argument("--no-match-resonance", action="store_true", help="keep the preset's mold mass")
    p.add_argument("--n", type=cells, help=CELLS_HELP)
    p.add_argument("--model", choices=[m for m in MODEL_NAMES if m != "analytic"])
    p.add_argument("--start", choices=["equilibrium", "pressures"],
                   help="static equilibrium (default) or servo.initial_pressure in both chambers")
    p.add_argument("--casting-speed", type=positive_float, metavar="M_S", help="casting speed [m/s]")
    p.add_argument("--integrator", choices=INTEGRATORS)
    output_argument(p, "--out", "FILE.h5", "write every signal, the spec and the configuration (HDF5)",
            suffixes=(".h5", ".hdf5"))
    output_argument(p, "--csv", "FILE.csv", "write every signal as CSV, a column NAME [unit] each",
                    suffixes=(".csv",), stdout=True)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--spec", metavar="FILE", help="run a run specification as written (a --write-spec JSON file, "
                                                  "or a simulate --out / serve --record HDF5 file); --duration "
                                                  "replaces its duration, --set KEY=VALUE of the plant's keys "
                                                  "(beam, servo, discretization, end_stops, friction) changes the "
                                                  "plant and keeps the controller and filters as written")
    output_argument(p, "--write-spec", "FILE.json",
            "write the prepared run specification (mold mass matched, filters designed) and stop "
            "(no other output)", suffixes=(".json",))
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("condition", help="closed-loop T(jω) and the technical condition Re T > 0 at a frequency")
    plant_arguments(p)
    p.add_argument("--frequency", type=positive_float, required=True, metavar="HZ",
                   help="where the filter would go [Hz]")
    p.add_argument("--loop", choices=LAW_KINDS, default="p",
                   help="the loop to check: P alone (default) or P with the plant's designed filters")
    p.add_argument("--probe-amplitude", type=positive_float, metavar="M",
                   help="probe amplitude of the simulation [m] (default 1e-5)")
    p.add_argument("--no-simulate", action="store_true", help="model only (no probing simulations)")
    p.add_argument("--json", action="store_true",
                   help='print {"frequency_hz", "T_model", "T_sim", "satisfied", ...}')
    p.set_defaults(func=cmd_condition)
