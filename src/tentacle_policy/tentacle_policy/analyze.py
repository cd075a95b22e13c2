"""``ros2 run tentacle_policy analyze BAG... --out DIR [--design DESIGN.yaml]``: the replay analysis.

Reads recorded bags (rosbag2 directories of the MCAP storage, or single MCAP files; a
killed recorder's bag is mended into ``DIR/recovered/`` first, never in place), prints the paper's Tables I and II as
measured beside the paper's numbers, and writes ``report.md``, ``table1.csv``,
``table2.csv``, ``episodes.csv`` and the plots into DIR (see
:mod:`tentacle_policy.analysis`). Bad input: a message naming the file and the rule,
exit code 2, no traceback. No rclpy: this runs on any machine with the bags.
"""
from __future__ import annotations

import argparse
import sys

import yaml

from tentacle_model import DesignError, TendonDesign
from tentacle_model.paths import DESIGNS, InputNotFoundError, resolve_input
from tentacle_policy.analysis import AnalysisError, analyze_bags, format_tables


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="analyze", description="Sim-vs-real replay analysis of recorded episodes (the paper's Tables I, II).")
    parser.add_argument("bags", nargs="+", metavar="BAG",
                        help="bag directories written by the recorder or `ros2 bag record -s mcap` (or .mcap files)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    parser.add_argument("--design", metavar="DESIGN.yaml",
                        help="design file to use instead of the design recorded in the bags")
    return parser


def main(argv=None) -> int:
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse has printed the usage and the problem
        return int(exc.code or 0)
    try:
        design = TendonDesign.from_yaml(resolve_input(args.design, *DESIGNS, field="--design")) \
            if args.design else None  # a shipped design from any directory
    except InputNotFoundError as exc:
        print(f"analyze: {exc}", file=sys.stderr)
        return 2
    except (OSError, DesignError, yaml.YAMLError) as exc:
        print(f"analyze: --design {args.design}: {exc}", file=sys.stderr)
        return 2
    try:
        result = analyze_bags(args.bags, args.out, design)
    except AnalysisError as exc:
        print(f"analyze: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. an output folder that cannot be written
        print(f"analyze: {exc}", file=sys.stderr)
        return 2
    print(format_tables(result))
    for note in result["notes"]:
        print(f"note: {note}")
    print(f"report: {result['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
