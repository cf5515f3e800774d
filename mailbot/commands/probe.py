"""``mailbot probe``: hold the simulated sensors against field measurements."""

from __future__ import annotations

import argparse
import json
from typing import Any

from mailbot.commands.args import MAX_SAMPLES, count, seed


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    probe = verbs.add_parser(
        "probe",
        help="statistics of a simulated sensor at a fixed distance",
        description="Statistics of a simulated sensor at a fixed distance, to compare with field "
        "measurements (docs/ir.md, docs/ble.md).",
    )
    kinds = probe.add_subparsers(dest="sensor", required=True, metavar="SENSOR")
    beacon = kinds.add_parser(
        "beacon", help="BLE beacon: packets received and RSSI", description="A beacon at a fixed distance."
    )
    beacon.add_argument("--distance", type=float, required=True, metavar="M", help="metres")
    beacon.add_argument(
        "--people", action="store_true", help="a person standing in the line of sight (docs/ble.md)"
    )
    beacon.add_argument(
        "--samples", type=count(1, MAX_SAMPLES), default=1000, metavar="N", help="advertisements sent"
    )
    beacon.add_argument("--seed", type=seed, default=0)
    beacon.add_argument("--config", type=str, metavar="FILE", help="robot config (TOML) for the radio model")
    beacon.add_argument("--json", action="store_true")
    beacon.set_defaults(handler=_beacon)
    ir = kinds.add_parser(
        "ir",
        help="IR range sensor: valid readings and their spread",
        description="An IR sensor facing a flat wall.",
    )
    ir.add_argument(
        "--distance", type=float, required=True, metavar="M", help="perpendicular distance, metres"
    )
    ir.add_argument("--angle", type=float, default=0.0, metavar="DEG", help="beam incidence on the wall")
    ir.add_argument("--profile", default="gp2y0a41", help="gp2y0a41, gp2y0a21 or lineage")
    ir.add_argument("--samples", type=count(1, MAX_SAMPLES), default=1000, metavar="N")
    ir.add_argument("--seed", type=seed, default=0)
    ir.add_argument("--json", action="store_true")
    ir.set_defaults(handler=_ir)


def _show(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        print(f"{key:>10}  {value:.4f}" if isinstance(value, float) else f"{key:>10}  {value}")


def _beacon(args: argparse.Namespace) -> int:
    from pathlib import Path

    from mailbot import config
    from mailbot.sim.radio import probe

    ble = config.load(Path(args.config) if args.config else None).ble
    _show(
        probe(args.distance, people=args.people, samples=args.samples, seed=args.seed, config=ble), args.json
    )
    return 0


def _ir(args: argparse.Namespace) -> int:
    from mailbot.sim.ir import probe

    _show(probe(args.distance, args.angle, args.profile, args.samples, args.seed), args.json)
    return 0
