"""``mailbot calibrate``: fit sensor models to field measurements and store them in the config."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mailbot.errors import MailbotError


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
    _add_output_options(rssi, "ble")
    rssi.set_defaults(handler=_rssi)
    ir = kinds.add_parser(
        "ir",
        help="each IR sensor's d = a·V^b from distance_m,volts rows",
        description="Fit each Sharp IR sensor's own d_cm = a·V^b to distance_m,volts rows (one sensor; "
        "name it with --sensor) or sensor,distance_m,volts rows (sensor front/rear or 0/1), a header "
        "optional. Readings on the fold (at or nearer than the highest voltage) are dropped.",
    )
    ir.add_argument("file", metavar="FILE.csv")
    ir.add_argument(
        "--sensor",
        dest="only_sensor",
        choices=("front", "rear"),
        help="whose rows these are (needed without a sensor column; with one, fit only this sensor)",
    )
    _add_output_options(ir, "ir")
    ir.set_defaults(handler=_ir)


def _add_output_options(parser: argparse.ArgumentParser, section: str) -> None:
    """The plot, config and JSON options every fit has; ``section`` is the config table written."""
    parser.add_argument(
        "--plot",
        metavar="FILE",
        help="where to write the plot of the fit (.png or .svg; default: STEM-fit.png here)",
    )
    parser.add_argument("--no-plot", action="store_true", help="do not write a plot")
    parser.add_argument(
        "--write-config",
        nargs="?",
        const="",
        metavar="CONFIG",
        help=f"store the fit in the robot config's [{section}] section (default: the robot's config file)",
    )
    parser.add_argument("--json", action="store_true")


def _plot_path(args: argparse.Namespace) -> Path | None:
    return None if args.no_plot else Path(args.plot or f"{Path(args.file).stem}-fit.png")


def _config_target(args: argparse.Namespace) -> Path | None:
    """The config file ``--write-config`` names (its default: the robot's), or None without it."""
    from mailbot import config

    if args.write_config is None:
        return None
    return Path(args.write_config) if args.write_config else config.default_path()


def _rssi(args: argparse.Namespace) -> int:
    from mailbot import config
    from mailbot.calibration import MIN_PATH_LOSS_EXPONENT, fit_path_loss, plot_fit, read_rssi_csv

    distances, rssi = read_rssi_csv(Path(args.file))
    fit = fit_path_loss(distances, rssi)
    if not fit.path_loss_exponent >= MIN_PATH_LOSS_EXPONENT:
        raise MailbotError(
            f"{args.file}: the fitted path-loss exponent is {fit.path_loss_exponent:.3g}, below "
            f"{MIN_PATH_LOSS_EXPONENT}: the RSSI does not fall with distance; is the file distance_m,rssi?"
        )
    plot = _plot_path(args)
    if plot is not None:
        plot_fit(fit, distances, rssi, plot)
    written = None
    target = _config_target(args)
    if target is not None:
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


def _ir(args: argparse.Namespace) -> int:
    import sys

    from mailbot import config
    from mailbot.ir import PROFILES
    from mailbot.ir_calibration import fit_ir, plot_ir_fit, read_ir_csv
    from mailbot.plot import check_plot_path

    path = Path(args.file)
    target = _config_target(args)
    robot = config.load(target)  # the profile the robot uses sets the valid range checked against
    profile = PROFILES[robot.ir.profile]  # the config checked the name
    plot = _plot_path(args)
    if plot is not None:
        check_plot_path(plot)
    readings = read_ir_csv(path, args.only_sensor)
    fits = [
        fit_ir(r.distances_m, r.volts, profile, sensor, source=f"{path}:{r.last_line}")
        for sensor, r in readings.items()
    ]
    if plot is not None:
        plot_ir_fit(fits, readings, profile, plot)
    values = {key: value for fit in fits for key, value in fit.config_values().items()}
    written = None
    if target is not None:
        config.update(target, "ir", values)
        written = str(target)
    if args.json:
        print(
            json.dumps(
                {
                    "profile": profile.name,
                    "sensors": {fit.sensor: fit.as_dict() for fit in fits},
                    "config": written,
                    "plot": str(plot) if plot else None,
                }
            )
        )
        return 0
    for fit in fits:
        dropped = (
            f"; dropped {fit.dropped_samples} readings at {fit.dropped_distances} distances "
            "at or nearer than the peak (the fold)"
            if fit.dropped_samples
            else ""
        )
        print(
            f"{fit.sensor}: d = {fit.a_cm:.3f}·V^{fit.b:.4f} cm, residual {fit.residual_rms_cm:.2f} cm RMS "
            f"over {fit.samples} readings at {len(fit.distances)} distances, "
            f"{fit.distances[0]:g}–{fit.distances[-1]:g} m{dropped}"
        )
        for warning in fit.warnings:
            print(f"warning: {warning}", file=sys.stderr)
    if plot is not None:
        print(f"plot: {plot}")
    if written:
        print(f"wrote [ir] {', '.join(f'{k} = {v}' for k, v in values.items())} to {written}")
    return 0
