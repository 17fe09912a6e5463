"""`muaori bag repair BAG`: close a bag that a killed run left open.

A run killed hard (SIGKILL, a power cut of the process) leaves its bag open: its metadata.yaml
and its mcap file as they were at the last flush, which rosbags and `ros2 bag` open, but
without the mcap summary and the final counts. `repair` rewrites it as a closed bag (every
complete message kept, the original mcap file kept beside it as `<name>.mcap.cut`); a bag
that is closed already is left as it is.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import BagError
from .common import print_json
from .help import add_verb


def register(subparsers) -> None:
    parser = add_verb(subparsers, "bag", help="bags of `muaori run`: repair one a killed run left open",
                      doc=__doc__, examples=["muaori bag repair runs/demo-20250101T120000Z/bag"])
    actions = parser.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    repair = add_verb(actions, "repair", help="rewrite an open (cut) bag as a closed one",
                      doc=__doc__, examples=["muaori bag repair runs/a/bag"])
    repair.add_argument("bag", metavar="BAG", type=Path,
                        help="the bag folder (or the run folder of `muaori run --out` that holds it)")
    repair.add_argument("--json", action="store_true", help="one JSON object on stdout")
    repair.set_defaults(func=run_repair)


def run_repair(args: argparse.Namespace) -> int:
    from ..io.bag import is_complete, looks_like_bag, repair_bag

    bag = args.bag / "bag" if (args.bag / "bag").is_dir() else args.bag
    if not looks_like_bag(bag):
        raise BagError(f"{args.bag} is not a rosbag2 bag (no metadata.yaml, no .mcap file)")
    was_closed = is_complete(bag)
    kept = repair_bag(bag)
    report = {"bag": str(bag), "messages": kept, "repaired": not was_closed}
    if args.json:
        print_json(report)
    elif was_closed:
        print(f"{bag} is closed already ({kept} messages): nothing to do")
    else:
        print(f"{bag} closed: {kept} messages kept (the cut mcap file kept as *.mcap.cut)")
    return 0
