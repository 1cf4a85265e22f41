"""The friction command: the friction force on the mold from a recording,
estimated with the model of a preset (docs/friction.md)."""

from __future__ import annotations

import math
import sys

import numpy as np

from moldosc.cli.common import (
    last_run_of,
    non_negative_seconds,
    output_argument,
    override_arguments,
    positive_float,
    print_json,
    whole_number,
)
from moldosc.config import load_plant
from moldosc.errors import ConfigError
from moldosc.friction_model import FRICTION_FILES
from moldosc.io import atomic_dir

#: Most harmonics of the friction model (each is two states of the filter; the sampling's Nyquist frequency
#: bounds them further).
MAX_HARMONICS = 200

#: What the command's JSON keeps of an estimate it does not trust (no per-cycle figures, no accuracy).
UNTRUSTED_KEYS = ("source", "model", "mold_sensor", "frequency_hz", "harmonics", "analysed_from_s",
                  "casting_speed_m_s", "consistency", "missing_samples", "warnings")


def cmd_friction(args) -> int:
    from moldosc.engine import read_spec
    from moldosc.friction.observer import INCONSISTENT, Measurements
    from moldosc.friction_case import accuracy, analyse, model_differences, observer_spec
    from moldosc.recordings import read_recording, sample_times, uniform_sampling

    if args.mold and args.mold_acceleration:
        raise ConfigError("--mold and --mold-acceleration: give the mold's position or its acceleration, not both")
    if args.no_mold and (args.mold or args.mold_acceleration):
        raise ConfigError("--no-mold: estimates from the pressures and the piston alone; leave out --mold and "
                          "--mold-acceleration")
    # The model first: a bad preset or --set is refused before the recording is read.
    plant = load_plant(args.preset, args.config, args.overrides)
    if plant.sensors is None:
        raise ConfigError(f"--preset {args.preset}: no [sensors] section: the observer weighs the sensors by their "
                          "noise levels; give a plant with one (e.g. nucor-testbed-friction)")
    rec = read_recording(args.file)
    mold_sensor, mold_column = "none", None
    if args.mold_acceleration:
        mold_sensor, mold_column = "acceleration", args.mold_acceleration
    elif args.mold or (not args.no_mold and rec.has("mold")):
        mold_sensor, mold_column = "position", args.mold or "mold"
    wanted = [(args.piston, "piston position", "position"), (args.pressure_a, "chamber A pressure", "pressure"),
              (args.pressure_b, "chamber B pressure", "pressure")]
    if mold_column:
        wanted.append((mold_column, f"mold {mold_sensor}", mold_sensor))
    truth_column = args.truth or ("mold_force" if rec.has("mold_force") else None)
    if truth_column:
        wanted.append((truth_column, "friction truth", "force"))
    selected = rec.select(wanted)
    # On the recording's uniform grid: a gap in its time axis, like an empty cell, is a missing sample, which the
    # filter predicts across.
    times, selected = last_run_of(args, sample_times(rec, args.rate, selected[0].size), selected)
    sampling = uniform_sampling(times, f"{args.file}: time")
    placed = [sampling.place(values) for values in selected]
    piston, pa, pb, *rest = placed
    t = sampling.time
    mold = rest.pop(0) if mold_column else None
    truth = rest.pop(0) if truth_column else None
    data = Measurements(time=t, piston=piston, pressure_a=pa, pressure_b=pb,
                        mold=mold if mold_sensor == "position" else None,
                        mold_acceleration=mold if mold_sensor == "acceleration" else None)
    model = observer_spec(plant)
    analysis = analyse(plant, model, data, mold_sensor, harmonics=args.harmonics,
                       frequency_hz=args.frequency, start_s=args.start)
    warnings = list(analysis.warnings)
    if str(args.file).lower().endswith((".h5", ".hdf5")):
        try:
            differences = model_differences(read_spec(args.file).text, model, plant.operation.casting_speed)
        except ConfigError:
            differences = []  # a file without a run specification of its own: nothing to compare
        if differences:
            warnings.append(f"the recording's own run specification is of another plant than the model "
                            f"{plant.name}: {'; '.join(differences[:4])}"
                            + (f" (and {len(differences) - 4} more)" if len(differences) > 4 else ""))
    estimate, cycles, start = analysis.estimate, analysis.cycles, analysis.start_s
    result = {
        "source": str(args.file), "model": plant.name, "mold_sensor": mold_sensor,
        "frequency_hz": estimate.frequency_hz, "harmonics": estimate.harmonics, "analysed_from_s": start,
        "standard_deviation_n": estimate.standard_deviation, "casting_speed_m_s": plant.operation.casting_speed,
        "settling_s": estimate.settling_s, "consistency": estimate.consistency,
        # Samples of the grid where a signal the estimate reads is missing.
        "missing_samples": int(np.logical_or.reduce([np.isnan(v) for v in placed[:len(placed) - bool(truth_column)]])
                               .sum()),
        "warnings": warnings,
        **({"accuracy": accuracy(estimate, truth, start)} if truth is not None else {}),
        **cycles.to_dict(),
    }
    if not estimate.consistent:
        # An estimate its own model does not explain (×10 the innovations its noise predicts): no per-cycle
        # figures, no report, a negative answer; the reasons as they are.
        for warning in warnings:
            print(f"warning: {warning}", file=sys.stderr)
        if args.json:
            print_json({k: v for k, v in result.items() if k in UNTRUSTED_KEYS} | {"trusted": False})
        else:
            print(f"{args.file}: no friction estimate: the filter's consistency is {estimate.consistency:.3g}, more "
                  f"than {INCONSISTENT:g} (about 1 where the model {plant.name} and the sensors' noise describe the "
                  "recording): per-cycle figures would describe the misfit, not the friction; see the warnings")
        return 1
    result["trusted"] = True
    if args.out:
        from moldosc.reports.friction import write_friction

        with atomic_dir(args.out) as work:
            write_friction(work, str(args.file), estimate, cycles, plant.operation.casting_speed, result, truth)
    if args.json:
        print_json(result)
        return 0
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)
    sensors = {"none": "the pressures and the piston (no mold sensor)",
               "position": "the pressures, the piston and the mold position",
               "acceleration": "the pressures, the piston and the mold acceleration"}[mold_sensor]
    print(f"{args.file}: friction on the mold from {sensors} (model {plant.name}); "
          f"{estimate.frequency_hz:.5g} Hz, {estimate.harmonics} "
          f"harmonics, {len(cycles.starts)} cycles from {start:.2f} s")
    print(f"  estimate's standard deviation (smoother, steady state): {estimate.standard_deviation:.0f} N; the "
          f"filter settles in {estimate.settling_s:.3g} s; consistency {estimate.consistency:.3g} (about 1: the "
          "model and the sensors' noise describe the recording)")
    mid = [0, len(cycles.starts) // 2, len(cycles.starts) - 1]
    print(f"  {'cycle at [s]':>13s} {'peak-peak [kN]':>15s} {'mean [kN]':>10s} {'neg. strip [kN]':>16s} "
          f"{'pos. strip [kN]':>16s} {'energy [J]':>11s}")
    for i in mid:
        print(f"  {cycles.starts[i]:13.3f} {1e-3 * cycles.peak_to_peak[i]:15.3f} {1e-3 * cycles.mean[i]:10.3f} "
              f"{1e-3 * cycles.negative_strip_mean[i]:16.3f} {1e-3 * cycles.positive_strip_mean[i]:16.3f} "
              f"{cycles.dissipated[i]:11.2f}")
    print(f"  trend of the per-cycle mean: {cycles.trend_n_per_s:+.2f} N/s")
    if cycles.changes:
        for c in cycles.changes:
            size = f"{100 * c.relative:+.1f} %" if math.isfinite(c.relative) else "from nothing"
            print(f"  change detected at {c.detected_s:.3f} s (cycle from {c.cycle_start_s:.3f} s): "
                  f"{'up' if c.direction > 0 else 'down'}, {size} in the per-cycle RMS")
    else:
        print("  no change detected (CUSUM on each cycle's RMS)")
    if truth is not None:
        a = accuracy(estimate, truth, start)
        pp, smoothed, filtered = a["truth_peak_to_peak_n"], a["smoothed_rms_relative"], a["filtered_rms_relative"]
        if smoothed is None or filtered is None:
            print(f"  against the recorded truth {truth_column!r}, which does not vary: RMS error "
                  f"{a['smoothed_rms_n']:.3g} N smoothed, {a['filtered_rms_n']:.3g} N filtered")
        else:
            print(f"  against the recorded truth {truth_column!r} (peak to peak {1e-3 * float(pp or 0):.3f} kN): RMS "
                  f"error {100 * smoothed:.2f} % smoothed, {100 * filtered:.2f} % filtered")
    if args.out:
        print(f"  figures and friction.json written to {args.out}")
    return 0


def _harmonics(text: str) -> int:
    return whole_number(text, 0, MAX_HARMONICS)


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("friction", help="the friction force on the mold from a recording, with a model")
    p.add_argument("file", help="recording: .csv (header row), .mat or .h5/.hdf5 (simulate --out, serve --record)")
    p.add_argument("--preset", required=True, help="the plant's model, with its [sensors] noise levels")
    p.add_argument("--piston", default="piston", metavar="COL", help="piston position column (default: piston)")
    p.add_argument("--pressure-a", default="pressure_a", metavar="COL", help="chamber A pressure (default: pressure_a)")
    p.add_argument("--pressure-b", default="pressure_b", metavar="COL", help="chamber B pressure (default: pressure_b)")
    p.add_argument("--mold", metavar="COL", help="mold position column (default: mold, if the recording has it)")
    p.add_argument("--mold-acceleration", metavar="COL", help="a mold accelerometer's column instead [m/s²]")
    p.add_argument("--no-mold", action="store_true", help="estimate from the pressures and the piston alone")
    p.add_argument("--truth", metavar="COL",
                   help="a friction column to compare with (default: mold_force, if the recording has it)")
    p.add_argument("--rate", type=positive_float, metavar="HZ", help="sample rate, if there is no time column")
    p.add_argument("--harmonics", type=_harmonics, metavar="K",
                   help="harmonics in the friction model (default 20 with a mold sensor, 10 without)")
    p.add_argument("--frequency", type=positive_float, metavar="HZ",
                   help="the oscillation frequency (default: the piston's strongest)")
    p.add_argument("--start", type=non_negative_seconds, metavar="S",
                   help="analyse cycles from S seconds on (default: once the filter has settled, five time constants "
                        "of its slowest pole)")
    override_arguments(p)
    output_argument(p, "--out", "DIR", "write " + ", ".join(FRICTION_FILES), folder=True, files=FRICTION_FILES,
                    room=650_000)  # 1.3 × the 499 kB of the friction case's recording (du -sb)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_friction)
