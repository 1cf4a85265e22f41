"""Commands about the plant model: presets, show, freqresp, modes, discretization, tune."""

from __future__ import annotations

from moldosc import analysis
from moldosc.analysis.freqresp import MAX_POINTS, MIN_POINTS
from moldosc.beam import MODEL_NAMES, FdBeam, beam_model
from moldosc.cli.common import (
    CELLS_HELP,
    EXIT_NEGATIVE,
    beam_choice,
    cell_list,
    cells,
    output_argument,
    plant_arguments,
    plant_of,
    positive_float,
    print_json,
    stdout_taken,
    whole_number,
    write_outputs,
)
from moldosc.config import list_presets, load_plant, parameter_table, parse_override
from moldosc.errors import ConfigError, MoldoscError
from moldosc.io import FIGURE_SUFFIXES, write_csv
from moldosc.progress import terminal_progress


def cmd_presets(args) -> None:
    for name in list_presets():
        plant = load_plant(name)
        print(f"{name:16s} {plant.description}")

def cmd_show(args) -> None:
    plant = plant_of(args)
    if args.json:
        print_json(plant.model_dump())
        return
    print(f"{plant.name}: {plant.description}")
    for key, value, unit, meaning in parameter_table(plant):
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key:32s} {shown:>14s} {unit:10s} {meaning}")
    for c in plant.calibration:
        print(f"  calibrated: {c.param} for {c.describe()} ({c.model})")

def cmd_freqresp(args) -> None:
    plant = plant_of(args)
    model = beam_model(plant, *beam_choice(args, plant, "analytic"))
    fr = analysis.frequency_response(model, args.fmin, args.fmax, args.points)
    plot = None
    if args.plot:
        from moldosc.plotting import frequency_response_plot, save_figure

        figure = frequency_response_plot([fr], f"{plant.name}: x_m / x_p ({model.label})")
        plot = lambda path: save_figure(figure, path)  # noqa: E731
    write_outputs([(args.plot, plot), (args.csv, fr.to_csv)])
    if args.json:
        print_json(fr.to_dict())
        return
    if stdout_taken(args):
        return
    print(f"{plant.name}, {model.label}: {len(fr.frequency_hz)} points from {args.fmin:g} to {args.fmax:g} Hz; "
          "gain = |x_m/x_p| (dimensionless)")
    for p in fr.peaks:
        print(f"  peak {p.frequency_hz:12.6f} Hz  gain {p.gain:10.4f}")
    if not fr.peaks:
        print("  no local maximum of |H| in the range")

def cmd_modes(args) -> int:
    plant = plant_of(args)
    model, n = beam_choice(args, plant, plant.discretization.model)
    if model == "analytic":
        raise MoldoscError("model = 'analytic': modes are computed for a finite-difference model (fd, fd-collocated)")
    beam = FdBeam(plant.beam, n or plant.discretization.n, model)
    if args.lowest is not None:
        return _lowest_modes(args, plant, beam)
    with terminal_progress(f"modes {beam.label}", quiet=args.json) as progress:
        result = analysis.modes(beam, _method(args), progress)
    verdict = 0 if result.stable else EXIT_NEGATIVE
    write_outputs([(args.csv, result.to_csv)])
    if args.json:
        print_json(result.to_dict())
        return verdict
    if stdout_taken(args):
        return verdict
    told = {"stable": "stable", "unstable": "UNSTABLE",
            "unresolved": f"NOT RESOLVED: within the eigen-solver's resolution ±{result.resolution:.2g} 1/s of 0"}
    print(f"{plant.name}, {beam.label}: {len(result.modes)} modes, max Re λ = {result.max_real_eig:.4g} 1/s "
          f"({told[result.verdict]})")
    shown = result.modes if args.all else result.modes[:12]
    for m in shown:
        print(f"  natural {m.frequency_hz:14.4f} Hz  damped {m.damped_frequency_hz:14.4f} Hz  "
              f"damping ratio ζ = {m.damping_ratio:.4e}")
    if len(shown) < len(result.modes):
        print(f"  … {len(result.modes) - len(shown)} more (--all)")
    return verdict

def _method(args) -> str:
    return "dense" if args.dense else "auto"

def _lowest_modes(args, plant, beam) -> int:
    if args.dense or args.all:
        raise ConfigError(f"--lowest with {'--dense' if args.dense else '--all'}: the lowest modes come from the "
                          "second-order form without the full spectrum; leave one out", key="lowest")
    unknowns = len(beam.dof_positions)
    if args.lowest > unknowns:
        raise ConfigError(f"--lowest {args.lowest}: {beam.label} has {unknowns} unknowns, so at most {unknowns} "
                          "modes", key="lowest")
    found = analysis.lowest_modes(beam, 0.0, at_least=args.lowest)
    rows: list[list[object]] = [["frequency_hz", "damped_frequency_hz", "damping_ratio"]]
    rows += [[m.frequency_hz, m.damped_frequency_hz, m.damping_ratio] for m in found]
    write_outputs([(args.csv, lambda target: write_csv(target, rows))])
    if args.json:
        print_json({"model": beam.label, "lowest": args.lowest, "modes": [m.to_dict() for m in found]})
        return 0
    if stdout_taken(args):
        return 0
    if not found:
        print(f"{plant.name}, {beam.label}: no oscillatory mode (every eigenvalue found is real: overdamped)")
        return 0
    print(f"{plant.name}, {beam.label}: the {len(found)} lowest modes (no stability verdict: leave --lowest out "
          "for every eigenvalue)")
    for m in found:
        print(f"  natural {m.frequency_hz:14.4f} Hz  damped {m.damped_frequency_hz:14.4f} Hz  "
              f"damping ratio ζ = {m.damping_ratio:.4e}")
    return 0

def cmd_discretization(args) -> int:
    plant = plant_of(args)
    if any(parse_override(text)[0] == ["discretization", "n"] for text in args.overrides):
        raise ConfigError("--set discretization.n: the study runs every n of --n; leave the --set out",
                          key="override")
    model, _ = beam_choice(args, plant, "fd")
    with terminal_progress("discretization", quiet=args.json) as progress:
        study = analysis.discretization_study(plant, args.n, model, _method(args), progress)
    verdict = EXIT_NEGATIVE if study.unstable_n or study.unresolved_n else 0
    plot = None
    if args.plot:
        from moldosc.plotting import discretization_plot, save_figure

        figure = discretization_plot([study], f"{plant.name}: {model}")
        plot = lambda path: save_figure(figure, path)  # noqa: E731
    write_outputs([(args.plot, plot), (args.csv, study.to_csv)])
    if args.json:
        print_json(study.to_dict())
        return verdict
    if stdout_taken(args):
        return verdict
    print(f"{plant.name}, {model}; analytic resonance {study.analytic_resonance_hz:.6f} Hz (gain |x_m/x_p| "
          f"{study.analytic_resonance_gain:.4f}), damped natural {study.analytic_damped_natural_hz:.6f} Hz; "
          "/analytic: ratio to the analytic value")
    print(f"  {'n':>5s} {'max Re λ [1/s]':>14s} {'stable':>7s} {'damped [Hz]':>12s} {'/analytic':>10s} "
          f"{'resonance [Hz]':>14s} {'/analytic':>10s} {'time [s]':>9s}")
    for r in study.rows:
        shown = {"stable": "yes", "unstable": "NO", "unresolved": "?"}[r.verdict]
        print(f"  {r.n:5d} {r.max_real_eig_per_s:14.4g} {shown:>7s} {r.damped_natural_hz:12.5f} "
              f"{r.normalized_damped_natural:10.6f} {r.resonance_hz:14.5f} {r.normalized_resonance:10.6f} "
              f"{r.time_s:9.2f}")
    if study.unstable_n:
        why = (": the one-sided boundary stencils of fd-collocated make its stiffness non-symmetric (docs/beam.md); "
               "use --model fd") if model == "fd-collocated" else ""
        print(f"  unstable for n = {', '.join(map(str, study.unstable_n))}{why}")
    if study.unresolved_n:
        print(f"  ? not resolved for n = {', '.join(map(str, study.unresolved_n))}: the largest real part lies within "
              "the dense eigen-solver's resolution ε‖A‖₁ of zero (resolution_per_s in --json/--csv)")
    return verdict

def cmd_tune(args) -> None:
    plant = plant_of(args)
    model, n = beam_choice(args, plant, "analytic")
    result = analysis.tune(
        plant,
        args.param,
        target_resonance_hz=args.target_resonance,
        target_peak_gain=args.target_peak_gain,
        model=model,
        n=n,
    )
    if args.json:
        print_json(result.to_dict())
        return
    unit = analysis.TUNABLE[result.param]
    value = f"{result.value:.10g}" + (" (dimensionless factor on I)" if unit == "-" else f" {unit}")
    if result.quantity == "resonance_hz":
        what = f"resonance {result.achieved:.8g} Hz (target {result.target:g} Hz)"
    else:
        what = f"peak gain |x_m/x_p| {result.achieved:.8g} (dimensionless; target {result.target:g})"
    print(f"{plant.name}, {result.model}: {result.param} = {value} gives {what}")


def _points(text: str) -> int:
    return whole_number(text, MIN_POINTS, MAX_POINTS)


def _mode_count(text: str) -> int:
    return whole_number(text, 1, MAX_LOWEST_MODES)


#: At most this many lowest modes (``--lowest``): beyond it the full spectrum is the faster way.
MAX_LOWEST_MODES = 500

DENSE_HELP = ("every eigenvalue by dense LAPACK on the 8n × 8n state matrix (O(n³); the default takes the faster "
              "of it and the sliced second-order analysis, O(n²))")


#: Free space one figure needs: 1.3 × the 61 kB of the largest measured (`freqresp --plot`, 1400 px wide).
FIGURE_ROOM = 80_000


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("presets", help="list the shipped plants")
    p.set_defaults(func=cmd_presets)

    p = sub.add_parser("show", help="print every parameter of a plant with its unit")
    plant_arguments(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("freqresp", help="frequency response x_m/x_p and its peaks")
    plant_arguments(p)
    p.add_argument("--model", choices=MODEL_NAMES, help="beam model (default analytic)")
    p.add_argument("--n", type=cells, help=CELLS_HELP)
    p.add_argument("--fmin", type=positive_float, default=0.5, help="Hz (default 0.5)")
    p.add_argument("--fmax", type=positive_float, default=50.0, help="Hz (default 50)")
    p.add_argument("--points", type=_points, default=2000,
                   help=f"log-spaced points, {MIN_POINTS} to {MAX_POINTS} (default 2000)")
    p.add_argument("--json", action="store_true")
    output_argument(p, "--plot", "FILE.png", "write the figure (.png, .pdf, .svg)", suffixes=FIGURE_SUFFIXES,
                    room=FIGURE_ROOM)
    output_argument(p, "--csv", "FILE.csv", "write frequency_hz,magnitude,phase_deg per point", suffixes=(".csv",),
                    stdout=True)
    p.set_defaults(func=cmd_freqresp)

    p = sub.add_parser("modes", help="eigenfrequencies and damping of the discretized beam (piston end held)")
    plant_arguments(p)
    p.add_argument("--model", choices=[m for m in MODEL_NAMES if m != "analytic"])
    p.add_argument("--n", type=cells, help=CELLS_HELP)
    p.add_argument("--all", action="store_true", help="print every mode")
    p.add_argument("--lowest", type=_mode_count, metavar="K",
                   help="only the K lowest modes, without the full spectrum and its stability verdict (fast at any n)")
    p.add_argument("--dense", action="store_true", help=DENSE_HELP)
    p.add_argument("--json", action="store_true")
    output_argument(p, "--csv", "FILE.csv", "write frequency_hz,damped_frequency_hz,damping_ratio per mode",
                    suffixes=(".csv",), stdout=True)
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("discretization", help="stability, resonance and runtime against n")
    plant_arguments(p)
    p.add_argument("--n", type=cell_list, required=True, metavar="N1,N2,...")
    p.add_argument("--model", choices=[m for m in MODEL_NAMES if m != "analytic"], help="beam model (default fd)")
    p.add_argument("--dense", action="store_true", help=DENSE_HELP)
    p.add_argument("--json", action="store_true")
    output_argument(p, "--plot", "FILE.png", "write the figure (.png, .pdf, .svg)", suffixes=FIGURE_SUFFIXES,
                    room=FIGURE_ROOM)
    output_argument(p, "--csv", "FILE.csv", "write the table, one row per n", suffixes=(".csv",), stdout=True)
    p.set_defaults(func=cmd_discretization)

    p = sub.add_parser("tune", help="match one parameter to a target resonance or peak gain")
    plant_arguments(p)
    p.add_argument("--param", choices=list(analysis.TUNABLE), required=True)
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--target-resonance", type=positive_float, metavar="HZ")
    target.add_argument("--target-peak-gain", type=positive_float, metavar="G")
    p.add_argument("--model", choices=MODEL_NAMES, help="beam model (default analytic)")
    p.add_argument("--n", type=cells, help=CELLS_HELP)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_tune)
