"""The diagnose command: what a recording of a running oscillator shows."""

from __future__ import annotations

import math
from pathlib import Path

from moldosc.cli.common import (
    EXIT_NEGATIVE,
    last_run_of,
    output_argument,
    override_arguments,
    positive_float,
    print_json,
    seconds,
    whole_number,
)
from moldosc.config import load_plant
from moldosc.errors import ConfigError
from moldosc.io import atomic_dir

#: The files ``--out`` writes (:func:`moldosc.reports.diagnosis.write_diagnosis`; a test holds it to this list).
DIAGNOSIS_FILES = ("spectra.png", "diagnosis.png", "diagnosis.json")


def cmd_diagnose(args) -> int:
    from moldosc.analysis.diagnosis import SECOND_TONE_SHARE, SNR_THRESHOLD, VELOCITY_SHARE, diagnose_signals
    from moldosc.recordings import is_acceleration, read_recording, sample_times

    if args.mold and args.mold_acceleration:
        raise ConfigError("--mold and --mold-acceleration: the mold is one signal; give its position or its "
                          "acceleration, not both")
    if (args.config or args.overrides) and not args.preset:
        raise ConfigError("--config / --set modify the --preset model the condition is checked with: give --preset")
    # The model first: a bad --config is refused before the recording is read and analysed.
    model = load_plant(args.preset, args.config, args.overrides) if args.preset else None
    rec = read_recording(args.file)
    if args.mold_acceleration:
        column, acceleration = args.mold_acceleration, True
        unit = rec.unit(column) if rec.has(column) else None
        if unit is not None and not is_acceleration(unit):
            # The column says what it holds: a declared position is not read as an acceleration.
            raise ConfigError(f"--mold-acceleration {column!r}: {args.file} declares its unit {unit!r}, not an "
                              "acceleration (m/s^2, mm/s^2, g); give it as --mold, or name the column's unit")
    else:
        column = args.mold or "mold"
        acceleration = is_acceleration(rec.unit(column)) if rec.has(column) else False
    wanted = [(args.piston, "piston position", "position"),
              (column, "mold acceleration" if acceleration else "mold position",
               "acceleration" if acceleration else "position")]
    if args.reference or rec.has("reference"):
        wanted.append((args.reference or "reference", "reference", "position"))
    piston, mold, *rest = rec.select(wanted)
    t = sample_times(rec, args.rate, piston.size)
    t, (piston, mold, *rest) = last_run_of(args, t, [piston, mold, *rest])
    d = diagnose_signals(t, piston, mold, mold_is_acceleration=acceleration, reference=rest[0] if rest else None,
                         orders=args.orders, source=str(args.file), start=args.start, end=args.end)
    conditions = []
    if model is not None and d.recommended_hz:
        from moldosc.checks import diagnosis_conditions

        conditions = [c.to_dict() for c in diagnosis_conditions(d, model)]
    result = d.to_dict() | {"condition": conditions}
    if args.out:
        from moldosc.reports.diagnosis import write_diagnosis

        with atomic_dir(args.out) as work:
            write_diagnosis(d, result, work, Path(args.file).name)
    verdict = 0 if d.periodic else EXIT_NEGATIVE
    if args.json:
        print_json(result)
        return verdict
    sampling = (f"{d.sample_rate_hz:.6g} Hz sampling, {100 * d.missing_fraction:.2f} % samples missing; mold from "
                f"its {d.mold_from}")
    if not d.periodic:
        print(f"{args.file}: {sampling}")
        print("  " + span_text(d))
        print(f"  no periodic oscillation found: {d.no_oscillation}; nothing further is claimed")
        if args.out:
            print(f"  figures and diagnosis.json written to {args.out}")
        return verdict
    print(f"{args.file}: f₀ = {d.fundamental_hz:.5f} Hz, {d.periods} whole periods ({d.window_s[0]:.3f}–"
          f"{d.window_s[1]:.3f} s), {sampling}")
    print("  " + span_text(d))
    acc = d.mold_from == "acceleration"
    print(f"  {'order':>5s} {'f [Hz]':>9s} {'piston [mm]':>12s} {'SNR':>8s} {'mold [mm]':>12s} {'SNR':>8s} "
          f"{'mold/piston':>12s}")
    for hp, hm, (k, _, ratio) in zip(d.piston.harmonics, d.mold.harmonics, d.amplification):
        both = d.significant("piston", k) and d.significant("mold", k)
        mark = "  ← resonance" if k in d.resonant_orders else ("" if both else "  (below the noise threshold)")
        shown = f"{ratio:12.3f}" if both and math.isfinite(ratio) else f"{'—':>12s}"
        print(f"  {k:5d} {hp.frequency_hz:9.4f} {1e3 * hp.amplitude:12.5f} {_snr(d.snr['piston'][k - 1])} "
              f"{1e3 * hm.amplitude:12.5f} {_snr(d.snr['mold'][k - 1])} {shown}{mark}")
    print(f"  SNR: amplitude over the local noise floor of the spectrum; a line counts from {SNR_THRESHOLD:g}×"
          + (" (mold SNR of its acceleration)" if acc else ""))
    if d.dropped_orders:
        lo, hi = d.dropped_orders[0], d.dropped_orders[-1]
        print(f"  harmonic{'s' if hi > lo else ''} {lo}{f'–{hi}' if hi > lo else ''} not analysed: above "
              f"80 % of the Nyquist frequency ({0.5 * d.sample_rate_hz:.4g} Hz) of the sampling")
    thd = {k: (f"{100 * v:.2f} %" if math.isfinite(v) else "— (no harmonic above the noise threshold)")
           for k, v in d.velocity_thd.items()}
    print(f"  velocity THD (from the significant harmonics): piston {thd['piston']}, mold {thd['mold']}")
    if d.resonance_excited:
        print("  a resonance is being excited: " + ", ".join(
            f"harmonic {k} ({d.amplification[k - 1][1]:.3f} Hz) reaches the mold amplified "
            f"{d.amplification[k - 1][2]:.1f}× (fundamental: {d.amplification[0][2]:.2f}×)" for k in d.resonant_orders))
    else:
        print("  no resonance excited: no significant harmonic is amplified beyond 3× the lever's ratio")
    if d.piston_line:
        line = d.piston_line
        print(f"  a second oscillation in the piston at {line.frequency_hz:.4g} Hz, {1e3 * line.amplitude:.5f} mm "
              f"(SNR {line.snr:.3g}), not a harmonic of f₀: the harmonics and THD above describe only the part at "
              "f₀ and its multiples" + ("; it is too large to separate them from it, so no resonance or filter is "
                                        "claimed" if line.amplitude >= SECOND_TONE_SHARE * d.piston.amplitude(1)
                                        else ""))
    if d.free_line:
        print(f"  free (non-harmonic) line in the mold: {d.free_line.frequency_hz:.3f} Hz, "
              f"{1e3 * d.free_line.amplitude:.5f} mm, SNR {d.free_line.snr:.3g} (a lightly damped mode ringing)")
    elif not acc:
        print("  no free (non-harmonic) line of the beam's own in the mold above the noise threshold")
    # A harmonic is worth a filter by what it adds to the mold's velocity, amplified by the beam or not.
    cause = ""
    if d.recommended_hz:
        orders = {round(f / d.fundamental_hz) for f in d.recommended_hz}
        cause = (" (harmonics that the beam amplifies)" if orders <= set(d.resonant_orders) else
                 f" (harmonics that add ≥ {100 * VELOCITY_SHARE:g} % each to the mold velocity's distortion, "
                 "whether the beam amplifies them or the piston carries them)")
    print("  recommended filter frequencies: " + (", ".join(f"{f:.4g} Hz" for f in d.recommended_hz) or "none")
          + cause)
    if d.reference_t is not None:
        print(f"  T = x_p/r at f₀ from the data: {d.reference_t.real:.4g} {d.reference_t.imag:+.4g}j "
              "(the recorded reference has no content at the harmonics, so T there needs --preset)")
    for c in conditions:
        t_sim = complex(*c["T_sim"])
        print(f"  condition at {c['frequency_hz']:.4g} Hz (model {args.preset}): T = x_p/r = {t_sim.real:.4g} "
              f"{t_sim.imag:+.4g}j, {'satisfied' if c['satisfied'] else 'VIOLATED'}")
    if not args.preset and d.recommended_hz:
        print("  condition check: give --preset NAME to check it with a model at the recording's frequency")
    elif args.preset and not d.recommended_hz:
        print(f"  condition check (model {args.preset}): none to make, no filter is recommended")
    if args.out:
        print(f"  figures and diagnosis.json written to {args.out}")
    return verdict


def _snr(value: float) -> str:
    return f"{value:8.3g}" if value < 1e6 else f"{'>1e6':>8s}"


def span_text(d) -> str:
    """The part analysed, in words: the given span, the transient left out, or the whole record."""
    part = f"analysing {d.span_s[0]:.3f}–{d.span_s[1]:.3f} s"
    if d.span_from == "given":
        return f"{part} (--start/--end; the recording spans {d.record_s[0]:.3f}–{d.record_s[1]:.3f} s)"
    if d.span_from == "settled":
        return (f"{part}: the first {d.transient_s:.3f} s are the start-up transient (harmonic amplitudes of "
                "sliding windows settle there; --start S chooses yourself)")
    if d.settling is not None and not d.settling.checked:
        return f"{part}: the whole recording (too short to look for a start-up transient)"
    if d.settling is None:
        return f"{part}: the whole recording"
    return f"{part}: the whole recording (no start-up transient: harmonic amplitudes of sliding windows stay settled)"


def _orders(text: str) -> int:
    from moldosc.analysis.diagnosis import MAX_ORDERS

    return whole_number(text, 1, MAX_ORDERS)


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("diagnose", help="harmonics, amplification, resonance and filter advice from a recording")
    p.add_argument("file", help="recording: .csv (header row), .mat or .h5/.hdf5")
    p.add_argument("--piston", default="piston", metavar="COL", help="piston position column (default: piston)")
    p.add_argument("--mold", metavar="COL", help="mold position column (default: mold)")
    p.add_argument("--mold-acceleration", metavar="COL", help="use a mold acceleration column instead [m/s²]")
    p.add_argument("--reference", metavar="COL", help="reference column (default: 'reference' if present)")
    p.add_argument("--rate", type=positive_float, metavar="HZ", help="sample rate, if there is no time column")
    p.add_argument("--orders", type=_orders, default=6, metavar="K",
                   help="harmonics 1…K analysed (default 6; those above 80 %% of Nyquist are left out, with a word)")
    p.add_argument("--start", type=seconds, metavar="S",
                   help="analyse from S seconds on (default: where the start-up transient has settled)")
    p.add_argument("--end", type=seconds, metavar="S", help="analyse up to S seconds (default: the recording's end)")
    p.add_argument("--preset", help="check the technical condition with this model at the recording's frequency")
    override_arguments(p)
    output_argument(p, "--out", "DIR", "write spectra.png, diagnosis.png and diagnosis.json", folder=True,
                    files=DIAGNOSIS_FILES, room=350_000)  # 1.3 × the 264 kB of the testbed's (du -sb)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_diagnose)
