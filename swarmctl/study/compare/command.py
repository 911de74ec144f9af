"""``swarmctl compare`` and ``python -m swarmctl.study.compare``: options and what they run."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from swarmctl.argv import ArgumentParser, integer
from swarmctl.control.law import CONTROLLER_KINDS
from swarmctl.errors import ConfigError
from swarmctl.study.compare.flights import CONDITIONS, DEFAULT_MISSIONS, compare
from swarmctl.study.compare.plots import plot_comparison
from swarmctl.study.compare.results import write_results
from swarmctl.study.compare.tables import check_claim, format_conditions, format_gains, format_table
from swarmctl.study.compare.tune import TUNE_MISSIONS, format_tuning, tune

__all__ = ["add_arguments", "main", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``swarmctl compare`` (shared by ``python -m swarmctl.study.compare``)."""
    parser.add_argument("--missions", nargs="+", default=list(DEFAULT_MISSIONS), metavar="MISSION",
                        help="mission files, or shipped missions by name (fig09-row-keeping)")
    parser.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    parser.add_argument(
        "--controllers", nargs="+", default=list(CONTROLLER_KINDS), choices=list(CONTROLLER_KINDS)
    )
    parser.add_argument(
        "--out", metavar="DIR", help="write the comparison figures and every flight's log here"
    )
    parser.add_argument("--jobs", type=integer(1, 64), default=min(2, os.cpu_count() or 1), help="flights in parallel")
    parser.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    parser.add_argument(
        "--tune", action="store_true", help="rerun the gain search for P and PID and print it"
    )
    parser.add_argument("--results", metavar="DOCS", help="regenerate DOCS/results.md and DOCS/figures/")
    parser.add_argument("--quick-bench", action="store_true", help="with --results: `swarmctl bench --quick`")


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m swarmctl.study.compare",
        description="Fly missions with ADRC, P and PID under wind, gusts and noise; print a markdown table.",
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """``swarmctl compare`` with parsed options."""
    if args.jobs < 1:
        raise ConfigError(f"--jobs {args.jobs}: allowed: 1 or more")
    if args.results:
        print(write_results(args.results, quick_bench=args.quick_bench, jobs=args.jobs))
        return 0
    if args.tune:
        missions = args.missions if args.missions != list(DEFAULT_MISSIONS) else list(TUNE_MISSIONS)
        chosen, rows, adrc_settle = tune(missions, jobs=args.jobs)
        print(format_tuning(rows, adrc_settle))
        print()
        print(format_gains(chosen))
        return 0
    out = Path(args.out) if args.out else None
    results = compare(
        args.missions,
        args.conditions,
        args.controllers,
        log_root=None if out is None else out / "logs",
        jobs=args.jobs,
    )
    print(format_conditions(args.conditions))
    print()
    print(format_gains(controllers=args.controllers))
    print()
    print(format_table(results))
    for check in check_claim(results):
        print()
        print(check.text())
    if out is not None:
        for path in plot_comparison(results, out):
            print(path)
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                [{k: v for k, v in r.__dict__.items() if not k.startswith("series")} for r in results],
                indent=2,
                default=str,
            )
            + "\n"
        )
    return 0

