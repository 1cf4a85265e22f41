"""Many runs: sweep and robustness (on Dask)."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from moldosc.cli.common import (
    LAW_KINDS,
    output_argument,
    override_arguments,
    plant_of,
    positive_float,
    print_json,
    resolved,
    say,
    whole_number,
)
from moldosc.errors import ConfigError
from moldosc.progress import terminal_progress

if TYPE_CHECKING:
    from moldosc.sweeps.cluster import RemoteCluster

#: Every file a sweep's or a study's report may write.
SWEEP_REPORT_FILES = ("report.md", "summary.json", "curves.png", "heatmap.png", "histograms.png")
ROBUSTNESS_REPORT_FILES = ("report.md", "robustness.json", "bands.png", "tradeoff.png")


def _zetas(text: str) -> list[float]:
    values = []
    for item in text.split(","):
        value = positive_float(item)
        if not value <= 1:
            raise argparse.ArgumentTypeError(f"{item!r}: a filter's ζ lies in (0, 1]")
        values.append(value)
    return values


def _metrics(text: str) -> list[str]:
    return [m.strip() for m in text.split(",") if m.strip()]


def _seed(text: str) -> int:
    return whole_number(text, 0, 2**63 - 1)


def _workers(text: str) -> int:
    return whole_number(text, 1, 1024)


def _samples(text: str) -> int:
    return whole_number(text, 1, 1_000_000)


def _engine_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", default="local", metavar="local|serial|tls://HOST:PORT",
                   help="where the runs go: an embedded Dask cluster (default), this process, or an existing "
                        "cluster's scheduler (over TLS with --tls-dir; tcp:// only with --trusted-cluster)")
    p.add_argument("--workers", type=_workers, metavar="K", help="worker processes of the local cluster "
                   "(default: one per core)")
    p.add_argument("--tls-dir", metavar="DIR", help="the TLS certificates for a tls:// scheduler: ca.pem (the "
                   "cluster's authority), cert.pem and key.pem (this client's)")
    p.add_argument("--trusted-cluster", action="store_true",
                   help="reach a tcp:// scheduler unencrypted and unauthenticated, stating that every machine of "
                        "that cluster is trusted (its workers' results are unpickled in this process)")


def engine_of(args) -> str | RemoteCluster:
    """The ``scheduler`` argument of a sweep from the command line's engine options."""
    if args.scheduler in ("local", "serial"):
        for flag, given in (("--tls-dir", args.tls_dir is not None), ("--trusted-cluster", args.trusted_cluster)):
            if given:
                raise ConfigError(f"{flag} applies to a scheduler given by address; --scheduler {args.scheduler} "
                                  "runs on this machine: leave it out")
        return args.scheduler
    from moldosc.sweeps.cluster import RemoteCluster

    return RemoteCluster(args.scheduler, args.tls_dir, args.trusted_cluster)


def cmd_sweep(args) -> int:
    from moldosc.sweeps import space_of, sweep
    from moldosc.sweeps.evaluate import metrics_for
    from moldosc.sweeps.store import parts_of

    if args.report and resolved(args.report) == resolved(parts_of(args.out)):
        raise ConfigError(f"--report {args.report}: that is where the sweep keeps --out's unfinished rows; give the "
                          "report a folder of its own", key="report")
    plant = plant_of(args)
    metrics = [m for text in args.metric for m in _metrics(text)] or metrics_for(
        args.controller or plant.operation.controller)
    space = space_of(plant, args.grid, args.sample, args.samples or 0, args.method, args.seed)
    try:
        with terminal_progress("sweep", quiet=args.json) as progress:
            result = sweep(plant, space, metrics=metrics, controller=args.controller, design=args.design,
                           duration=args.duration, out=args.out, resume=args.resume, scheduler=engine_of(args),
                           workers=args.workers, progress=progress)
    except KeyboardInterrupt:
        parts = parts_of(args.out)
        if parts.exists():
            print(f"moldosc sweep: the finished samples are kept in {parts}; give the same command with --resume "
                  "to compute the rest", file=sys.stderr)
        raise
    if args.report:
        from moldosc.io import atomic_dir
        from moldosc.reports.sweep import sweep_report

        with atomic_dir(args.report) as work:
            sweep_report(result, work)
    if args.json:
        print_json(result.to_dict())
        return 0
    counts = ", ".join(f"{n} {s}" for s, n in result.counts.items() if n)
    say(args, f"{len(result.table)} samples ({counts}) in {result.wall_s:.1f} s on {result.engine}; "
              f"{result.computed} computed now")
    say(args, f"table written to {result.path}" + (f", report to {args.report}" if args.report else ""))
    return 0


def cmd_robustness(args) -> int:
    from moldosc.sweeps.robustness import robustness

    plant = plant_of(args)
    with terminal_progress("robustness", quiet=args.json) as progress:
        result = robustness(plant, args.vary, zetas=args.zeta, design_at=args.design_at, samples=args.samples,
                            seed=args.seed, within=args.within, scheduler=engine_of(args), workers=args.workers,
                            progress=progress)
    if args.report:
        from moldosc.io import atomic_dir
        from moldosc.reports.robustness import robustness_report

        with atomic_dir(args.report) as work:
            robustness_report(result, work)
    if args.json:
        print_json(result.to_dict())
    else:
        from moldosc.reports.robustness import robustness_table

        print(robustness_table(result))
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    from moldosc.sweeps.evaluate import METRICS
    from moldosc.sweeps.robustness import DEFAULT_SAMPLES
    from moldosc.sweeps.space import METHODS

    p = sub.add_parser("sweep", help="run a grid or a sample of configuration values and tabulate metrics (Parquet)")
    p.add_argument("preset", nargs="?", help="preset name (see `moldosc presets`)")
    override_arguments(p)
    p.add_argument("--grid", action="append", default=[], metavar="KEY=START:STOP:COUNT",
                   help="a grid axis (repeatable: the grid is their product); ends absolute (2000:2400, "
                        "0.75GPa:1.8GPa), relative (-20%%:+20%%, ±10%%) or factors (x0.5:x3)")
    p.add_argument("--sample", action="append", default=[], metavar="KEY=DIST",
                   help="a sampled key (repeatable): a range as for --grid (uniform), uniform(LOW,HIGH), "
                        "normal(MEAN,SD) or normal(±P%%)")
    p.add_argument("--samples", type=_samples, metavar="N", help="draws of the --sample keys")
    p.add_argument("--method", choices=METHODS, default="sobol",
                   help="how samples are drawn: scrambled Sobol (N a power of 2), Latin hypercube, pseudo-random")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the draws (default 0)")
    p.add_argument("--metric", action="append", default=[], metavar="NAME[,NAME…]",
                   help=f"what to measure per sample: {', '.join(METRICS)} (default: all the controller has; the "
                        "mold-tracking law has no poles)")
    p.add_argument("--controller", choices=LAW_KINDS, help="control law (default operation.controller)")
    p.add_argument("--design", choices=["nominal", "each"], default="nominal",
                   help="filters designed at nominal and held fixed (default), or designed again per sample")
    p.add_argument("--duration", type=positive_float, metavar="S", help="simulated seconds per run "
                   "(default: the nominal's settling time)")
    _engine_arguments(p)
    output_argument(p, "--out", "FILE.parquet", "the table, one row per sample (written as samples finish)",
                    suffixes=(".parquet",), required=True)
    p.add_argument("--resume", action="store_true", help="complete the interrupted sweep at --out")
    output_argument(p, "--report", "DIR", "a summary with plots", folder=True, files=SWEEP_REPORT_FILES)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("robustness", help="the band of plant variations within which the filter design stays "
                                          "stable and removes the harmonic")
    p.add_argument("preset", nargs="?", help="preset name (see `moldosc presets`)")
    override_arguments(p)
    p.add_argument("--vary", action="append", default=[], required=True, metavar="KEY=RANGE",
                   help="a quantity and its range around nominal (repeatable): ±20%%, -50%%:+20%%, x0.5:x3, "
                        "LOW:HIGH")
    p.add_argument("--zeta", type=_zetas, metavar="Z,…", help="filter dampings to compare (default "
                   "operation.imc_zeta)")
    p.add_argument("--design-at", action="append", default=[], metavar="KEY=VALUE",
                   help="design the filters at this change of the plant instead of at nominal (repeatable)")
    p.add_argument("--samples", type=_samples, default=DEFAULT_SAMPLES,
                   help=f"Sobol samples of the joint study, a power of 2 (default {DEFAULT_SAMPLES})")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the samples (default 0)")
    p.add_argument("--within", type=positive_float, metavar="S",
                   help="seconds the harmonic has to fall 10× (default: the nominal run's length)")
    _engine_arguments(p)
    output_argument(p, "--report", "DIR", "the table, a plot of the bands and of the ζ trade-off", folder=True,
                    files=ROBUSTNESS_REPORT_FILES)
    p.add_argument("--json", action="store_true", help="print the study as JSON")
    p.set_defaults(func=cmd_robustness)

