"""The diagnose command: what a recording of a running oscillator shows."""

from __future__ import annotations

from pathlib import Path

from moldosc.cli.common import output_argument, override_arguments, positive_float, positive_int, print_json
from moldosc.config import load_plant
from moldosc.errors import ConfigError
from moldosc.io import atomic_dir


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
        print_json(result)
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
        print(f"  condition at {c['frequency_hz']:.4g} Hz (model {args.preset}): T = x_p/r = {t_sim.real:.4f} "
              f"{t_sim.imag:+.4f}j, {'satisfied' if c['satisfied'] else 'VIOLATED'}")
    if not conditions:
        print("  condition check: give --preset NAME to check it with a model at the recording's frequency")
    if args.out:
        print(f"  figures and diagnosis.json written to {args.out}")


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("diagnose", help="harmonics, amplification, resonance and filter advice from a recording")
    p.add_argument("file", help="recording: .csv (header row), .mat or .h5/.hdf5")
    p.add_argument("--piston", default="piston", metavar="COL", help="piston position column (default: piston)")
    p.add_argument("--mold", metavar="COL", help="mold position column (default: mold)")
    p.add_argument("--mold-acceleration", metavar="COL", help="use a mold acceleration column instead [m/s²]")
    p.add_argument("--reference", metavar="COL", help="reference column (default: 'reference' if present)")
    p.add_argument("--rate", type=positive_float, metavar="HZ", help="sample rate, if there is no time column")
    p.add_argument("--orders", type=positive_int, default=6, help="harmonics analysed (default 6)")
    p.add_argument("--preset", help="check the technical condition with this model at the recording's frequency")
    override_arguments(p)
    output_argument(p, "--out", "DIR", "write spectra.png, diagnosis.png and diagnosis.json", folder=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_diagnose)
