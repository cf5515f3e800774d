"""``mailbot calibrate``: fit sensor models to field measurements and store them in the config."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    calibrate = verbs.add_parser(
        "calibrate",
        help="fit a sensor model to measurements",
        description="Fit a sensor model to measurements.",
    )
    kinds = calibrate.add_subparsers(dest="sensor", required=True, metavar="SENSOR")
    rssi = kinds.add_parser(
        "rssi",
        help="path loss from distance_m,rssi rows",
        description="Fit RSSI at 1 m and the path-loss exponent to distance_m,rssi rows "
        "(a header is optional).",
    )
    rssi.add_argument("file", metavar="FILE.csv")
    rssi.add_argument(
        "--plot",
        metavar="FILE",
        help="where to write the plot of the fit (.png or .svg; default: STEM-fit.png here)",
    )
    rssi.add_argument("--no-plot", action="store_true", help="do not write a plot")
    rssi.add_argument(
        "--write-config",
        nargs="?",
        const="",
        metavar="CONFIG",
        help="store the fit in the robot config's [ble] section (default: the robot's config file)",
    )
    rssi.add_argument("--json", action="store_true")
    rssi.set_defaults(handler=_rssi)


def _rssi(args: argparse.Namespace) -> int:
    from mailbot import config
    from mailbot.calibration import fit_path_loss, plot_fit, read_rssi_csv

    distances, rssi = read_rssi_csv(Path(args.file))
    fit = fit_path_loss(distances, rssi)
    plot = None if args.no_plot else Path(args.plot or f"{Path(args.file).stem}-fit.png")
    if plot is not None:
        plot_fit(fit, distances, rssi, plot)
    written = None
    if args.write_config is not None:
        target = Path(args.write_config) if args.write_config else config.default_path()
        config.update(target, "ble", fit.config_values())
        written = str(target)
    if args.json:
        print(json.dumps({**fit.as_dict(), "config": written, "plot": str(plot) if plot else None}))
        return 0
    print(
        f"RSSI at 1 m {fit.rssi_at_1m_dbm:.1f} ± {fit.rssi_at_1m_stderr_db:.1f} dBm, "
        f"path-loss exponent {fit.path_loss_exponent:.2f} ± {fit.path_loss_exponent_stderr:.2f}, "
        f"residual {fit.residual_std_db:.1f} dB over {fit.samples} readings at {len(fit.distances)} distances"
    )
    print(f"mean RSSI reaches -90 dBm at {fit.distance_at(-90.0):.1f} m")
    if plot is not None:
        print(f"plot: {plot}")
    if written:
        print(f"wrote [ble] {', '.join(f'{k} = {v}' for k, v in fit.config_values().items())} to {written}")
    return 0
