"""``python -m kinect_retarget devices [--json]``: which sensors are plugged in and what each still needs."""

from __future__ import annotations

import argparse
import json

from ..reader.devices import scan_devices


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the scan as JSON instead of text")
    parser.add_argument("--no-probe", action="store_true",
                        help="do not send the harmless state read to a Kinect v1 motor")


def run(args: argparse.Namespace) -> int:
    scan = scan_devices(probe=not args.no_probe)
    print(json.dumps(scan.as_dict(), indent=2) if args.json else scan.text())
    return 0
