"""Long jobs: bench and reproduce."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from moldosc.cli.common import (
    check_folder_output,
    output_argument,
    override_arguments,
    positive_float,
    print_json,
    whole_number,
)
from moldosc.config import load_plant, load_preset, plant_differences
from moldosc.errors import ConfigError
from moldosc.io import atomic_dir
from moldosc.prepare import check_matched_overrides
from moldosc.progress import terminal_progress

#: Free space each case's report needs: 1.25 × what it took (`du -sb` of `moldosc reproduce CASE --out DIR`,
#: measured 2026-12-25), so that the check refuses no report that fits by more than that margin.
REPORT_ROOM = {case: round(1.25 * size) for case, size in {
    "nucor-testbed": 971_324, "nucor-caster": 1_008_284, "severstal": 974_237,
    "nucor-testbed-nonsinusoidal": 826_353, "nucor-caster-nonsinusoidal": 768_788,
    "nucor-testbed-friction": 714_259}.items()}

#: Every file a case report may write (:func:`moldosc.reports.case_report`; a test holds it to this list).
REPORT_FILES = ("report.md", "summary.json", "positions.png", "mold_velocity.png", "spectra.png", "spectra_zoom.png",
                "scheduling.png", "freqresp.png", "freqresp_zoom.png", "discretization.png", "spec-p.json",
                "spec-imc.json", "spec-imc_fundamental.json", "friction.png", "friction_cycles.png",
                "friction_loop.png")


#: Runs per configuration of the integrator table (their median is reported); the bound keeps a typo from
#: starting a benchmark of days.
DEFAULT_REPEAT = 3
MAX_REPEAT = 50


def _repeat(text: str) -> int:
    return whole_number(text, 1, MAX_REPEAT)


MIN_SOAK_S, MAX_SOAK_S = 1.0, 7200.0


def _soak_seconds(text: str) -> float:
    value = positive_float(text)
    if not MIN_SOAK_S <= value <= MAX_SOAK_S:
        raise argparse.ArgumentTypeError(f"{text!r}: a soak lasts {MIN_SOAK_S:g} … {MAX_SOAK_S:g} s")
    return value


def _refuse_others(args, table: str, others: tuple[str, ...], why: str) -> None:
    """Refuse the options of other tables given with ``table`` (they would be ignored)."""
    given = [flag for flag in others if getattr(args, flag.lstrip("-")) not in (None, False)]
    if given:
        raise ConfigError(f"{table} with {' and '.join(given)}: {why}")


def cmd_bench(args) -> None:
    from moldosc.benchmarks import run_bench

    if args.sweep:
        from moldosc.benchmarks.sweep import run_sweep_bench, sweep_bench_table

        _refuse_others(args, "--sweep", ("--repeat", "--fmu", "--soak", "--analyses"),
                       "the sweep's table measures each row once; those options set the other tables")
        with terminal_progress("bench --sweep", quiet=args.json) as progress:
            sweep_rows = run_sweep_bench(quick=args.quick, progress=progress)
        print_json([r.to_dict() for r in sweep_rows]) if args.json else print(sweep_bench_table(sweep_rows))
        return
    if args.analyses:
        from moldosc.benchmarks.analyses import analysis_table, run_analyses

        _refuse_others(args, "--analyses", ("--repeat", "--fmu", "--soak"), "the analyses' table times each "
                       "analysis once a way, in fresh processes; those options set the other tables")
        with terminal_progress("bench --analyses", quiet=args.json) as progress:
            rows = run_analyses(quick=args.quick, progress=progress)
        print_json([r.to_dict() for r in rows]) if args.json else print(analysis_table(rows))
        return
    if args.realtime and args.web is None:
        raise ConfigError("--realtime applies to --web (the served session's loop): give --web SECONDS, or leave "
                          "it out")
    if args.web is not None:
        from moldosc.benchmarks.web import run_web_bench, web_table

        _refuse_others(args, "--web", ("--quick", "--repeat", "--fmu", "--soak"),
                       "the web table is one served session of that length with a browser; those options set the "
                       "other tables")
        samples, baseline = run_web_bench(args.web, interval_s=min(60.0, args.web / 2), realtime=args.realtime)
        if args.json:
            print_json({"baseline": baseline, "samples": [dataclasses.asdict(s) for s in samples]})
        else:
            print(web_table(samples, baseline))
        return
    if args.soak is not None:
        from moldosc.benchmarks.soak import run_soak, soak_table

        _refuse_others(args, "--soak", ("--quick", "--repeat", "--fmu"),
                       "the soak is one served session of that length; those options set the other tables")
        soak = run_soak(args.soak)
        print_json(soak.to_dict()) if args.json else print(soak_table(soak))
        return
    if args.fmu:
        from moldosc.benchmarks.fmu import fmu_step_cost

        _refuse_others(args, "--fmu", ("--quick", "--repeat"), "the FMU's step cost is one fixed measurement per "
                       "controller; those options set the integrator table's runs")

        costs = fmu_step_cost()
        if args.json:
            print_json([c.__dict__ | {"realtime_factor": c.realtime_factor} for c in costs])
            return
        print(f"{'FMU controller':14s} {'steps':>6s} {'median [µs]':>12s} {'99.9 % [µs]':>12s} {'worst [µs]':>11s} "
              f"{'× real time':>12s} {'core step [µs]':>15s}")
        for cost in costs:
            print(f"{cost.controller:14s} {cost.steps:6d} {cost.median_us:12.2f} {cost.p999_us:12.2f} "
                  f"{cost.worst_us:11.1f} {cost.realtime_factor:12.1f} {cost.core_median_us:15.3f}")
        print("one step = fmi2SetReal + fmi2DoStep(0.5 ms) + fmi2GetReal through FMPy (ctypes); core step = "
              "Simulation.step inside Rust")
        return

    with terminal_progress("bench", quiet=args.json) as progress:
        result = run_bench(quick=args.quick, repeat=args.repeat or DEFAULT_REPEAT, progress=progress)
    if args.json:
        print_json(result.to_dict())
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
    for failure in result.peer_failures:
        print(f"peer failed: {failure}")
    print(f"one 2 kHz control step (modal-etd2, n = 35, {result.step_count} steps): "
          f"worst {result.worst_step_us:.1f} µs, 99.9 % {result.p999_step_us:.2f} µs")

def cmd_reproduce(args) -> None:
    from moldosc.reports import case_report, friction_report, waveform_report

    plant = load_plant(args.case, args.config, args.overrides)
    check_matched_overrides(plant, args.overrides)
    changes = plant_differences(load_preset(args.case), plant)
    if changes:
        # A modified case is another plant: the report says so where it describes the plant.
        plant = plant.model_copy(update={"description": f"{plant.description}. Modified from the case "
                                                        f"{args.case}: {'; '.join(changes)}."})
        print(f"reproducing {args.case} modified: {'; '.join(changes)}")
    out = Path(args.out or f"reports/{args.case}")
    # The default folder, which check_outputs did not see, and the case's own room for either.
    check_folder_output(out, "--out", REPORT_FILES, REPORT_ROOM[args.case])
    # Built aside and moved in when complete: a failure leaves no half report.
    # A non-sinusoidal waveform is the mold-tracking case; the sinusoid the sources' filter case.
    # A plant with friction is the friction case.
    write = case_report if plant.operation.waveform.kind == "sinusoidal" else waveform_report
    if plant.friction is not None:
        write = friction_report
    with atomic_dir(out) as work, terminal_progress(f"reproduce {args.case}") as progress:
        report = write(plant, work, progress=progress)
    print(f"report written to {out / report.markdown.name} (figures and summary.json beside it)")


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("bench", help="speed and accuracy of the integrators and their peers (prints a table)")
    p.add_argument("--quick", action="store_true", help="2 s simulated, fewer configurations (under a minute)")
    p.add_argument("--repeat", type=_repeat, help=f"runs per moldosc configuration (median; default {DEFAULT_REPEAT}, "
                   f"at most {MAX_REPEAT})")
    p.add_argument("--fmu", action="store_true", help="instead: the cost of one FMU step through FMPy")
    p.add_argument("--analyses", action="store_true",
                   help="instead: wall time of reproduce, the discretization table, modes and condition, each beside "
                        "the same analysis by dense LAPACK (--quick: the testbed, n = 20, 35, 100, 300)")
    p.add_argument("--sweep", action="store_true",
                   help="instead: the cost of a sweep's samples, the local cluster's scaling and the testbed's "
                        "robustness study (--quick: fewer samples, one ζ)")
    p.add_argument("--soak", type=_soak_seconds, metavar="SECONDS",
                   help=f"instead: serve the testbed at 1 kHz under a UDP P controller for SECONDS ({MIN_SOAK_S:g} … "
                        f"{MAX_SOAK_S:g}) and count its silences per watchdog time")
    p.add_argument("--web", type=_soak_seconds, metavar="SECONDS",
                   help="instead: serve the testbed with its web view, open it in headless Chromium (10 s window) "
                        "for SECONDS and print the page's frame rate, frame timing and memory, and the loop's "
                        "lateness")
    p.add_argument("--realtime", action="store_true",
                   help="with --web: the loop under SCHED_FIFO, as `serve --realtime` (needs CAP_SYS_NICE)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("reproduce", help="reproduce a case of the sources and write its report")
    p.add_argument("case", choices=["nucor-testbed", "nucor-caster", "severstal", "nucor-testbed-nonsinusoidal",
                                    "nucor-caster-nonsinusoidal", "nucor-testbed-friction"])
    output_argument(p, "--out", "DIR", "output folder (default reports/CASE)", folder=True,
                    files=REPORT_FILES)
    override_arguments(p)
    p.set_defaults(func=cmd_reproduce)
