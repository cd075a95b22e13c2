"""``ros2 run tentacle_policy recover BAG [--out FIXED]``: mend a killed recorder's bag.

A recorder killed by SIGKILL or a crash leaves a bag directory without metadata.yaml and
an MCAP file without its summary, maybe with a torn last record, which readers that need
them (rosbags) reject. This copies every complete record into a new bag directory and
writes its metadata.yaml as ``ros2 bag reindex`` would (:func:`tentacle_policy.bag_dir.recover_bag`):
by default ``<BAG>_recovered/`` beside BAG. An old single-file bag (``x.mcap``) is mended
into a file, by default ``x_recovered.mcap`` (:func:`tentacle_policy.mcap_writer.recover`).
BAG is never modified and an existing output is never overwritten. Prints the number of
messages kept. Bad input (no such bag, not MCAP, a corrupt chunk, an existing output): a
message naming it, exit code 2. No rclpy: this runs on any machine with the bag.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mcap.exceptions import McapError

from tentacle_policy.bag_dir import recover_bag
from tentacle_policy.mcap_writer import recover


def default_output(bag: Path) -> Path:
    if bag.is_dir():
        return bag.with_name(f"{bag.name}_recovered")
    return bag.with_name(f"{bag.stem}_recovered.mcap")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="recover", description="Mend the bag of a killed recorder into a finished, readable one.")
    parser.add_argument("bag", metavar="BAG", help="the bag directory (or old single .mcap file) a killed "
                                                   "recorder left; it is not modified")
    parser.add_argument("--out", metavar="FIXED",
                        help="the mended bag directory to write (default: <BAG>_recovered beside BAG; for a "
                             ".mcap file: <BAG stem>_recovered.mcap); never overwritten")
    return parser


def main(argv=None) -> int:
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse has printed the usage and the problem
        return int(exc.code or 0)
    bag = Path(args.bag)
    out = Path(args.out) if args.out else default_output(bag)
    if not bag.exists():
        print(f"recover: {bag}: no such bag directory or file", file=sys.stderr)
        return 2
    if out.exists():
        print(f"recover: {out}: exists; it is never overwritten (choose another --out)", file=sys.stderr)
        return 2
    try:
        kept = recover_bag(bag, out) if bag.is_dir() else recover(bag, out)
    except FileExistsError:  # created since the check above
        print(f"recover: {out}: exists; it is never overwritten (choose another --out)", file=sys.stderr)
        return 2
    except (OSError, ValueError, McapError, KeyError) as exc:
        # ValueError: not MCAP, no header, a CRC mismatch, no .mcap in the directory, a bad --out
        # name; KeyError: a message of an unknown channel
        print(f"recover: {bag}: cannot be recovered ({exc!r})", file=sys.stderr)
        return 2
    print(f"{bag}: {kept} messages kept in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
