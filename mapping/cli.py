"""``mailbot-map``: inspect, route, render and edit tunnel maps from the shell.

Exit codes: 0 success (warnings allowed), 1 the map or the request is wrong (each problem on one
line, ``FILE:LINE: …`` where it has a place), 2 usage error. Edits validate before they save and
leave every file byte-identical when they fail.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from mapping import store
from mapping.errors import EXIT_INVALID, EXIT_OK, MapError, run_verb
from mapping.formats import normalise_mac
from mapping.model import Junction, Side, TunnelMap
from mapping.planner import Route, all_routes, plan


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres (e.g. 12.5,-3), not {text!r}") from None
    return (x, y)


def _metres(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive length in metres, not {text!r}")
    return value


def _side(text: str) -> Side:
    try:
        return Side.parse(text)
    except MapError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _mac(text: str) -> str:
    mac = normalise_mac(text)
    if mac is None:
        raise argparse.ArgumentTypeError(
            f"malformed MAC {text!r}: expected six hex pairs like d0:6a:d2:02:42:eb"
        )
    return mac


# ------------------------------------------------------------------------ verbs


def _require(ref: str) -> store.LoadedMap:
    loaded = store.load(ref)
    loaded.require_valid()
    return loaded


def _ids(tmap: TunnelMap, *refs: str) -> list[str]:
    return [tmap.junction(ref).id for ref in refs]


def _junction_or_boundary(tmap: TunnelMap, ref: str) -> str:
    """A junction's id, or ``ref`` itself: a junction without a row marks the mapped area's edge.

    Whether such an edge is allowed is the validator's call (lineage files only), so it is
    reported with the rest of the edit's problems.
    """
    try:
        return tmap.junction(ref).id
    except MapError:
        return ref


def cmd_validate(args: argparse.Namespace) -> int:
    from mapping.terminal import counted

    loaded = store.load(args.map)
    for problem in loaded.problems:
        print(problem)
    tmap = loaded.map
    verdict = "invalid" if loaded.errors else "valid"
    print(
        f"{args.map}: {verdict}: {counted(len(tmap.junctions), 'junction')}, "
        f"{counted(len(list(tmap.links())), 'hallway')}, {counted(len(tmap.beacons), 'beacon')}; "
        f"{counted(len(loaded.errors), 'error')}, {counted(len(loaded.warnings), 'warning')}"
    )
    return EXIT_INVALID if loaded.errors else EXIT_OK


def cmd_show(args: argparse.Namespace) -> int:
    tmap = _require(args.map).map
    route = plan(tmap, *_ids(tmap, *args.route)) if args.route else None
    from mapping.terminal import describe, describe_route, draw

    print(draw(tmap, route))
    print()
    print(describe(tmap))
    if route is not None:
        print()
        print(describe_route(route))
    return EXIT_OK


def _print_route(route: Route, as_json: bool) -> None:
    if as_json:
        print(json.dumps(route.to_json()))
        return
    from mapping.terminal import describe_route

    print(describe_route(route))


def cmd_route(args: argparse.Namespace) -> int:
    tmap = _require(args.map).map
    if args.all:
        if args.origin or args.destination:
            raise MapError("route --all takes no FROM or TO")
        for route in all_routes(tmap):
            _print_route(route, as_json=True) if args.json else print(" ".join(route.path))
        return EXIT_OK
    if not (args.origin and args.destination):
        raise MapError("route needs FROM and TO (or --all)")
    _print_route(plan(tmap, *_ids(tmap, args.origin, args.destination)), args.json)
    return EXIT_OK


def cmd_render(args: argparse.Namespace) -> int:
    from mapping.render import render_map

    tmap = _require(args.map).map
    route = plan(tmap, *_ids(tmap, *args.route)) if args.route else None
    render_map(tmap, Path(args.output), route=route, title=str(args.map))
    print(f"wrote {args.output}")
    return EXIT_OK


def cmd_new(args: argparse.Namespace) -> int:
    store.create(Path(args.directory))
    print(f"created an empty map in {args.directory}")
    return EXIT_OK


def _edit(ref: str, change: Callable[[TunnelMap], str]) -> int:
    with store.editing(ref) as loaded:  # locked from the read to the write: no edit is lost
        before = list(loaded.problems)
        message = change(loaded.map)
        after = store.save(loaded, before)
    warnings = [p for p in after if not p.is_error]
    print(f"{message}" + (f" ({len(warnings)} warnings: mailbot-map validate {ref})" if warnings else ""))
    return EXIT_OK


def cmd_add(args: argparse.Namespace) -> int:
    def change(tmap: TunnelMap) -> str:
        tmap.add_junction(
            Junction(
                args.id,
                name=args.name,
                position=args.at,
                bearing_deg=args.bearing or 0.0,
                station=args.station,
                dock=args.dock,
            )
        )
        return f"added junction {args.id}"

    return _edit(args.map, change)


def cmd_remove(args: argparse.Namespace) -> int:
    def change(tmap: TunnelMap) -> str:
        jid = tmap.junction(args.id).id
        tmap.remove_junction(jid)
        return f"removed junction {jid} and the sides that led to it"

    return _edit(args.map, change)


def cmd_set(args: argparse.Namespace) -> int:
    def change(tmap: TunnelMap) -> str:
        junction = tmap.junction(args.id)
        updates: dict[str, object] = {}
        if args.name is not None:
            updates["name"] = args.name or None
        if args.at is not None:
            updates["position"] = args.at
        if args.bearing is not None:
            updates["bearing_deg"] = args.bearing
        if args.station is not None:
            updates["station"] = args.station == "yes"
        if args.dock is not None:
            updates["dock"] = args.dock == "yes"
        if not updates:
            raise MapError("set needs at least one of --name, --at, --bearing, --station, --dock")
        tmap.update_junction(replace(junction, **updates))  # type: ignore[arg-type]
        return f"updated junction {junction.id}"

    return _edit(args.map, change)


def cmd_link(args: argparse.Namespace) -> int:
    def change(tmap: TunnelMap) -> str:
        a = tmap.junction(args.a).id
        b = _junction_or_boundary(tmap, args.b)
        tmap.link(
            a,
            args.side,
            b,
            back=args.back,
            beacon=args.beacon,
            back_beacon=args.back_beacon,
            length_m=args.length,
            width_m=args.width,
        )
        back = tmap.junctions[b].side_towards(a) if b in tmap.junctions else None
        return f"linked {a} {args.side} → {b}" + (
            f" ({b} {back} → {a})" if back else " (edge of the mapped area)"
        )

    return _edit(args.map, change)


def cmd_unlink(args: argparse.Namespace) -> int:
    def change(tmap: TunnelMap) -> str:
        a = tmap.junction(args.a).id
        b = tmap.unlink(a, args.side)
        return f"unlinked {a} {args.side} from {b}"

    return _edit(args.map, change)


def cmd_beacon(args: argparse.Namespace) -> int:
    def change(tmap: TunnelMap) -> str:
        owner = next((bid for bid, mac in tmap.beacons.items() if mac == args.mac and bid != args.id), None)
        if owner is not None:
            raise MapError(f"MAC {args.mac} already belongs to beacon {owner!r}")
        tmap.set_beacon(args.id, args.mac)
        return f"beacon {args.id} = {args.mac}"

    return _edit(args.map, change)


# ------------------------------------------------------------------------ parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mailbot-map",
        description="Inspect, route, render and edit mailbot tunnel maps. MAP is a map directory "
        "(junctions.csv, beacons.csv, hallways.csv), a bare lineage junction CSV, or a bundled map "
        f"({', '.join(store.bundled_maps())}).",
    )
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    def verb(name: str, handler: Callable[[argparse.Namespace], int], text: str) -> argparse.ArgumentParser:
        sub = verbs.add_parser(name, help=text, description=text)
        sub.set_defaults(handler=handler)
        return sub

    sub = verb("validate", cmd_validate, "Check a map; exit 0 when valid (warnings allowed), 1 when not.")
    sub.add_argument("map", metavar="MAP")

    sub = verb("show", cmd_show, "Draw a map on the terminal and list its junctions.")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("--route", nargs=2, metavar=("FROM", "TO"), help="draw the route between two junctions")

    sub = verb("route", cmd_route, "Plan the shortest route and the action at each junction.")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("origin", metavar="FROM", nargs="?")
    sub.add_argument("destination", metavar="TO", nargs="?")
    sub.add_argument("--all", action="store_true", help="every ordered pair of junctions that has a route")
    sub.add_argument("--json", action="store_true", help="one JSON object per route")

    sub = verb("render", cmd_render, "Render a map (and optionally a route) to SVG or PNG.")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("--route", nargs=2, metavar=("FROM", "TO"))
    sub.add_argument("-o", "--output", required=True, metavar="FILE", help="FILE.svg or FILE.png")

    sub = verb("new", cmd_new, "Create an empty map directory.")
    sub.add_argument("directory", metavar="DIR")

    sub = verb("add", cmd_add, "Add a junction.")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("id", metavar="ID")
    sub.add_argument("--name")
    sub.add_argument(
        "--at", type=_point, metavar="X,Y", help="position in metres (write --at=-3,4 for negatives)"
    )
    sub.add_argument("--bearing", type=float, metavar="DEG", help="map bearing of the junction's North side")
    sub.add_argument("--station", action="store_true", help="mail can be sent from and delivered here")
    sub.add_argument("--dock", action="store_true", help="a charging dock stands here")

    sub = verb("set", cmd_set, "Change a junction's name, position, bearing or flags.")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("id", metavar="ID")
    sub.add_argument("--name")
    sub.add_argument("--at", type=_point, metavar="X,Y")
    sub.add_argument("--bearing", type=float, metavar="DEG")
    sub.add_argument("--station", choices=("yes", "no"))
    sub.add_argument("--dock", choices=("yes", "no"))

    sub = verb("remove", cmd_remove, "Remove a junction and every side that leads to it.")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("id", metavar="ID")

    sub = verb(
        "link",
        cmd_link,
        "Join junction A through SIDE to B; B's opposite side leads back unless --back says otherwise. "
        "Linking an existing link again updates its beacon, length or width.",
    )
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("a", metavar="A")
    sub.add_argument("side", metavar="SIDE", type=_side, help="N, E, S or W in A's own frame")
    sub.add_argument("b", metavar="B")
    sub.add_argument("--back", type=_side, metavar="SIDE", help="the side of B that leads back to A")
    sub.add_argument("--beacon", metavar="ID", help="the beacon met at B when leaving A this way")
    sub.add_argument("--back-beacon", metavar="ID", help="the beacon met at A when leaving B towards A")
    sub.add_argument("--length", type=_metres, metavar="M", help="hallway length in metres")
    sub.add_argument("--width", type=_metres, metavar="M", help="hallway width in metres")

    sub = verb("unlink", cmd_unlink, "Remove the hallway leaving A through SIDE (both ends).")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("a", metavar="A")
    sub.add_argument("side", metavar="SIDE", type=_side)

    sub = verb("beacon", cmd_beacon, "Set the MAC address of a beacon.")
    sub.add_argument("map", metavar="MAP")
    sub.add_argument("id", metavar="ID")
    sub.add_argument("mac", metavar="MAC", type=_mac)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_verb("mailbot-map", lambda: int(args.handler(args)))


if __name__ == "__main__":
    sys.exit(main())
