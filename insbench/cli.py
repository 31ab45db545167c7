"""Command line: a thin shell over the library (``python -m insbench --help``)."""

import argparse
import json
import sys

from .validation import InputError


def _cmd_check(args):
    from .selfcheck import format_report, run_checks

    report = run_checks()
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0 if all(report["passed"].values()) else 1


def build_parser():
    parser = argparse.ArgumentParser(
        prog="python -m insbench",
        description="insbench: does a learned corrector of INS errors beat a Kalman filter? "
        "Simulate a MEMS strapdown INS, run methods on seeded scenarios, rank them.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser(
        "check",
        help="verify the simulator on this machine",
        description="Verify the simulator: error-free round trip per trajectory family "
        "(3000 s at 100 Hz, must stay under 1 cm), sign conventions of a resting IMU (+g up, "
        "earth rate), Allan deviation at 1 s of each grade's noise against its density "
        "(within 10 %%), and strapdown throughput. Exit 1 if a check fails.",
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=_cmd_check)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"insbench: error: {exc}", file=sys.stderr)
        return 2
