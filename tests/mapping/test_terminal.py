"""Plain-text drawings and listings of maps and routes."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import pytest

from mapping import store
from mapping.model import Exit, Junction, Side, TunnelMap
from mapping.planner import plan
from mapping.terminal import ROBOT_CHAR, ROUTE_CHAR, describe, describe_route, draw, junction_keys, legend
from tests.mapping import sample_maps


def placed_map() -> TunnelMap:
    return sample_maps.placed_map(("mail", "j2", "tory", "j4", "lib"), last_is_dock=True)


def unplaced_map() -> TunnelMap:
    return sample_maps.unplaced_map(last_is_station=True)


def grid_and_legend(text: str) -> tuple[list[str], list[str]]:
    lines = text.splitlines()
    blank = len(lines) - 1 - lines[::-1].index("")  # the grid itself may have empty rows
    return lines[:blank], lines[blank + 1 :]


def find(grid: list[str], key: str) -> tuple[int, int]:
    """(column, row) of a one-character key, which must appear exactly once."""
    hits = [(line.index(key), row) for row, line in enumerate(grid) if key in line]
    assert len(hits) == 1, (key, grid)
    return hits[0]


def cell(grid: list[str], col: int, row: int) -> str:
    return grid[row][col] if col < len(grid[row]) else " "


def test_keys_follow_file_order() -> None:
    assert list(junction_keys(placed_map()).values()) == ["A", "B", "C", "D", "E"]


def test_keys_stay_unique_past_one_character() -> None:
    tmap = TunnelMap()
    for i in range(70):
        tmap.add_junction(Junction(f"j{i}", position=(float(i), 0.0)))
    keys = junction_keys(tmap)
    assert len(set(keys.values())) == 70
    assert {len(k) for k in keys.values()} == {2}


def test_grid_shows_every_key_and_legend_every_junction() -> None:
    tmap = placed_map()
    grid, legend = grid_and_legend(draw(tmap))
    keys = junction_keys(tmap)
    for key in keys.values():
        find(grid, key)
    for junction in tmap.junctions.values():
        (line,) = [entry for entry in legend if entry.startswith(keys[junction.id] + " ")]
        assert f" {junction.id} " in line
        assert (junction.name or "") in line
        assert ("[station]" in line) == junction.station
        assert ("[dock]" in line) == junction.dock
        assert f"beacon {tmap.junction_beacon(junction.id)}" in line


def test_grid_keeps_the_layout() -> None:
    grid, _ = grid_and_legend(draw(placed_map()))
    a, b, c, d, e = (find(grid, k) for k in "ABCDE")
    assert a[1] == b[1] == d[1] and c[1] == e[1] < a[1]  # the bottom row and the top row
    assert a[0] < b[0] == c[0] < d[0] == e[0]
    # 30 m across and 20 m up, with characters about twice as tall as wide.
    assert (b[0] - a[0]) / (a[1] - c[1]) == pytest.approx(2 * 30 / 20, rel=0.2)


def test_hallways_are_drawn_with_line_characters() -> None:
    grid, _ = grid_and_legend(draw(placed_map()))
    (ax, ay), (bx, _), (cx, cy) = find(grid, "A"), find(grid, "B"), find(grid, "C")
    assert {cell(grid, col, ay) for col in range(ax + 1, bx)} == {"-"}
    assert {cell(grid, cx, row) for row in range(cy + 1, ay)} == {"|"}
    assert ROUTE_CHAR not in "".join(grid)
    (dx, dy) = find(grid, "D")
    assert cell(grid, dx + 1, dy) == "."  # the side that leaves the mapped area


def test_route_hallways_are_marked() -> None:
    tmap = placed_map()
    route = plan(tmap, "mail", "lib")
    assert route.path == ("mail", "j2", "j4", "lib")
    grid, legend = grid_and_legend(draw(tmap, route))
    (ax, ay), (bx, _), (cx, cy), (dx, _), (ex, ey) = (find(grid, k) for k in "ABCDE")
    assert {cell(grid, col, ay) for col in range(ax + 1, dx) if col != bx} == {ROUTE_CHAR}
    assert {cell(grid, ex, row) for row in range(ey + 1, ay)} == {ROUTE_CHAR}
    assert {cell(grid, cx, row) for row in range(cy + 1, ay)} == {"|"}  # off the route
    assert {cell(grid, col, cy) for col in range(cx + 1, ex)} == {"-"}
    assert legend[-1] == "route mail → j2 → j4 → lib, 80 m"


def test_diagonal_hallways_lean_the_right_way() -> None:
    tmap = TunnelMap()
    for jid, pos in [("o", (0.0, 0.0)), ("ne", (10.0, 8.0)), ("se", (20.0, 0.0))]:
        tmap.add_junction(Junction(jid, position=pos))
    tmap.link("o", Side.N, "ne", back=Side.W)
    tmap.link("ne", Side.E, "se", back=Side.N)
    grid, _ = grid_and_legend(draw(tmap, width=41, height=11))
    (ox, _), (nx, _), (sx, _) = find(grid, "A"), find(grid, "B"), find(grid, "C")
    left = {ch for line in grid for ch in line[ox + 1 : nx]} - {" "}
    right = {ch for line in grid for ch in line[nx + 1 : sx]} - {" "}
    assert left == {"/"} and right == {"\\"}


def test_nearby_junctions_keep_their_own_keys() -> None:
    tmap = TunnelMap()
    for jid, pos in [("a", (0.0, 0.0)), ("b", (0.01, 0.0)), ("c", (100.0, 50.0))]:
        tmap.add_junction(Junction(jid, position=pos))
    grid, _ = grid_and_legend(draw(tmap))
    for key in "ABC":
        find(grid, key)


@pytest.mark.parametrize("width", [30, 50, 78, 120])
def test_lines_fit_the_width(width: int) -> None:
    tmap = placed_map()
    tmap.update_junction(replace(tmap.junctions["tory"], name="Tory Building and a very long name indeed"))
    route = plan(tmap, "mail", "tory")
    for text in (
        draw(tmap, route, width=width, height=12),
        draw(unplaced_map(), plan(unplaced_map(), "1", "4"), width=width),
        describe(tmap, width=width),
        describe_route(route, tmap, width=width),
    ):
        assert max(len(line) for line in text.splitlines()) <= width


def test_grid_fits_the_height() -> None:
    grid, _ = grid_and_legend(draw(placed_map(), height=8))
    assert len(grid) <= 8


def test_map_without_positions_lists_neighbours() -> None:
    text = draw(unplaced_map())
    lines = text.splitlines()
    assert "no positions" in lines[0]
    rows = {line.split()[0]: line.split()[1:] for line in lines[1:]}
    assert rows == {
        "1": ["N→2", "W→25"],
        "2": ["E→3", "S→1"],
        "3": ["N→4", "S→2"],
        "4": ["[station]", "W→3"],
    }
    assert ROUTE_CHAR not in text


def test_describe_gives_each_side_with_hallway_and_beacon() -> None:
    text = describe(placed_map())
    lines = text.splitlines()
    assert lines[0] == "5 junctions, 5 hallways, 0 beacons listed"
    j4 = lines.index("j4 beacon b4  at (60, 0)")
    assert lines[j4 + 1 : j4 + 4] == [
        '  N → lib "Library"  20 m long, 3 m wide  beacon b5',
        "  E → 99 (edge of the mapped area)  beacon b9",
        "  W → j2  30 m long, 3 m wide  beacon b2",
    ]
    assert 'lib "Library" [station] [dock] beacon b5  at (60, 20)' in lines


def test_describe_without_sizes_or_positions() -> None:
    lines = describe(unplaced_map()).splitlines()
    assert lines[1:4] == [
        "1 beacon 21",
        "  N → 2  beacon 12",
        "  W → 25 (edge of the mapped area)  beacon 15",
    ]


def test_describe_flags_a_side_with_no_way_back() -> None:
    tmap = unplaced_map()
    tmap.update_junction(tmap.junctions["3"].with_exit(Side.E, Exit("x", "1")))
    assert "  E → 1  (no side of 1 leads back)  beacon x" in describe(tmap).splitlines()


def test_describe_route_lists_actions_in_order_with_total() -> None:
    tmap = placed_map()
    route = plan(tmap, "mail", "lib")
    lines = describe_route(route).splitlines()
    assert lines[0] == "from mail, leave by East"
    assert [line.split()[:3] for line in lines[1:-1]] == [
        ["j2", "straight", "beacon"],
        ["j4", "left", "beacon"],
        ["lib", "arrive", "beacon"],
    ]
    assert [line.split()[-1] for line in lines[1:-1]] == ["b2", "b4", "b5"]
    assert lines[-1] == "total 80 m"
    named = describe_route(route, tmap).splitlines()
    assert named[0] == 'from mail "Mail room", leave by East'
    assert named[-2].split()[:3] == ["lib", '"Library"', "arrive"]


def test_describe_route_without_lengths() -> None:
    tmap = unplaced_map()
    lines = describe_route(plan(tmap, "1", "4")).splitlines()
    assert [line.split()[1] for line in lines[1:-1]] == ["right", "straight", "arrive"]
    assert lines[-1] == "total length unknown"


def test_describe_route_to_where_the_robot_is() -> None:
    assert describe_route(plan(placed_map(), "j2", "j2")) == "already at j2; 0 m"


def test_empty_map() -> None:
    assert draw(TunnelMap()) == "(no junctions)"
    assert describe(TunnelMap()) == "0 junctions, 0 hallways, 0 beacons listed"


def test_keys_stay_unique_past_two_characters() -> None:
    """Two capitals give 676 keys; the 677th junction reused 'AA', so a big map's legend was
    ambiguous. Past 676 junctions every key has three."""
    tmap = TunnelMap()
    for i in range(700):
        tmap.add_junction(Junction(f"j{i}", position=(float(i), 0.0)))
    keys = junction_keys(tmap)
    assert len(set(keys.values())) == 700
    assert {len(k) for k in keys.values()} == {3}
    assert list(keys.values())[:2] == ["AAA", "AAB"]


# ------------------------------------------------------------------ the robot, the panel


@cache
def carleton() -> TunnelMap:
    return store.load("carleton").map


def position(tmap: TunnelMap, jid: str) -> tuple[float, float]:
    pos = tmap.junctions[jid].position
    assert pos is not None
    return pos


def robot_at(grid: list[str]) -> tuple[int, int]:
    """(column, row) of the one ``@``."""
    assert sum(line.count(ROBOT_CHAR) for line in grid) == 1, grid
    return find(grid, ROBOT_CHAR)


#: ``draw(carleton())`` as it was before the robot, ``grid_only`` and :func:`legend` were added.
CARLETON_78X22 = r"""
  O\\
     \N\
        \\\
           \J\\
           /   \\\\
          /        \\I\
        //             \\\\
       /                   \H\
      K                    /  \\\
    //                    /      \\\
   L                     /          \F\
  /            D--------E           /  \\G
 /                \C--             /
M                  |              /
                   |             /
                    |          //
                    |         /
                    B        /
                     \      /
                      \\   /
                        \ /
                         A

A  Loeb             Loeb Building           [station]
B  Southam          Southam Hall            [station]
C  TunnelJunction   Tunnel junction         [station]
D  Library          MacOdrum Library        [station]
E  Azrieli/Tory     Azrieli Theatre / Tory  [station]
F  Steacie          Steacie                 [station]
G  Richcraft        Richcraft Hall          [station]
H  UC               University Centre       [station] [dock]  beacon UC
I  Canal            Canal Building          [station] [dock]  beacon Canal
J  Nicol            Nicol Building          [station]         beacon Nicol
K  Mackenzie/Minto  Mackenzie / Minto CASE  [station] [dock]  beacon Mackenzi…
L  Frontenac        Frontenac House         [station]         beacon Frontenac
M  ResComms         Residence Commons       [station] [dock]  beacon ResComms
N  CTTC             CTTC                    [station]         beacon CTTC
O  Robertson        Robertson Hall          [station]         beacon Robertson
"""[1:-1]


def test_drawing_without_a_robot_is_unchanged() -> None:
    assert draw(carleton()) == CARLETON_78X22
    assert draw(carleton(), robot=None, grid_only=False) == CARLETON_78X22


@pytest.mark.parametrize(("width", "height"), [(40, 12), (78, 22)])
@pytest.mark.parametrize(
    ("ends", "middle"), [("AB", (15.0, 0.0)), ("BC", (30.0, 10.0)), ("CE", (45.0, 20.0))]
)
def test_robot_midway_is_between_the_two_junctions(
    width: int, height: int, ends: str, middle: tuple[float, float]
) -> None:
    grid = draw(placed_map(), width=width, height=height, robot=middle, grid_only=True).splitlines()
    (c0, r0), (c1, r1) = find(grid, ends[0]), find(grid, ends[1])
    col, row = robot_at(grid)
    assert min(c0, c1) <= col <= max(c0, c1) and min(r0, r1) <= row <= max(r0, r1)
    assert (col, row) not in {(c0, r0), (c1, r1)}
    assert abs(col - (c0 + c1) / 2) <= 0.5 and abs(row - (r0 + r1) / 2) <= 0.5
    for key in "ABCDE":
        find(grid, key)  # no key covered


@pytest.mark.parametrize(("width", "height"), [(40, 12), (78, 22)])
@pytest.mark.parametrize("metres", [0.1, 3.0])  # within B's cell, then a cell or more away
@pytest.mark.parametrize(("dx", "dy"), [(-1, 0), (1, 0), (0, 1), (0, -1)])
def test_robot_is_on_the_side_of_the_junction_it_is_on(
    width: int, height: int, metres: float, dx: int, dy: int
) -> None:
    bx, by = position(placed_map(), "j2")  # B, where four ways meet (south is open floor)
    grid = draw(
        placed_map(), width=width, height=height, robot=(bx + dx * metres, by + dy * metres), grid_only=True
    ).splitlines()
    (kc, kr), (col, row) = find(grid, "B"), robot_at(grid)
    assert (col > kc, col < kc, row < kr, row > kr) == (dx > 0, dx < 0, dy > 0, dy < 0)  # rows grow down


def test_robot_on_a_junction_goes_just_right_of_its_key() -> None:
    tmap = placed_map()
    for key, jid in zip("ABCDE", tmap.junctions, strict=True):
        grid = draw(tmap, robot=position(tmap, jid), grid_only=True).splitlines()
        col, row = find(grid, key)
        assert robot_at(grid) == (col + 1, row)


def test_robot_beside_a_key_of_two_characters_is_past_both() -> None:
    tmap = TunnelMap()
    for i in range(70):
        tmap.add_junction(Junction(f"j{i}", position=(float(i % 10) * 10, float(i // 10) * 10)))
    key = junction_keys(tmap)["j32"]
    for dx, past in [(0.0, 2), (0.4, 2), (-0.4, -1)]:
        grid = draw(tmap, width=40, height=12, robot=(20.0 + dx, 30.0), grid_only=True).splitlines()
        hits = [(line.index(key), row) for row, line in enumerate(grid) if key in line]
        assert len(hits) == 1
        col, row = hits[0]
        assert robot_at(grid) == (col + past, row)


def test_robot_is_drawn_over_hallways_but_never_over_a_key() -> None:
    """At every junction and along every hallway of carleton, the drawing with the robot is the
    drawing without it but for one cell, which is not a key's and now holds ``@``."""
    tmap = carleton()
    plain = draw(tmap, grid_only=True).splitlines()
    width = max(len(line) for line in plain) + 2
    padded = [line.ljust(width) for line in plain]
    keys = set(junction_keys(tmap).values())
    points = [position(tmap, jid) for jid in tmap.junctions]
    for a, b in tmap.graph.edges:
        (xa, ya), (xb, yb) = position(tmap, a), position(tmap, b)
        points += [(xa + (xb - xa) * t, ya + (yb - ya) * t) for t in (0.02, 0.25, 0.5, 0.75, 0.98)]
    for point in points:
        grid = [line.ljust(width) for line in draw(tmap, robot=point, grid_only=True).splitlines()]
        assert len(grid) == len(padded)
        changed = [
            (col, row)
            for row, (old, new) in enumerate(zip(padded, grid, strict=True))
            for col, (was, now) in enumerate(zip(old, new, strict=True))
            if was != now
        ]
        assert len(changed) == 1, point
        col, row = changed[0]
        assert grid[row][col] == ROBOT_CHAR and padded[row][col] not in keys


def test_robot_is_drawn_over_the_route() -> None:
    tmap = placed_map()
    route = plan(tmap, "mail", "lib")
    grid = draw(tmap, route, robot=(15.0, 0.0), grid_only=True).splitlines()
    col, row = robot_at(grid)
    assert grid[row][col - 1] == grid[row][col + 1] == ROUTE_CHAR


@pytest.mark.parametrize(("width", "height"), [(40, 12), (78, 22)])
def test_robot_outside_the_map_is_clamped_to_the_edge(width: int, height: int) -> None:
    far = 1e6
    for tmap in (placed_map(), carleton()):
        for (x, y), (at_col, at_row) in [
            ((-far, -far), ("left", "bottom")),
            ((far, far), ("right", "top")),
            ((-far, far), ("left", "top")),
            ((far, -far), ("right", "bottom")),
        ]:
            text = draw(tmap, width=width, height=height, robot=(x, y), grid_only=True)
            grid = text.splitlines()
            col, row = robot_at(grid)
            assert col == (0 if at_col == "left" else width - 1)
            assert row == (0 if at_row == "top" else len(grid) - 1)
            assert len(grid) <= height and max(len(line) for line in grid) <= width
    # Out along one axis only: on the edge, level with where it is along the other.
    grid = draw(placed_map(), robot=(-far, 0.0), grid_only=True).splitlines()
    assert robot_at(grid) == (0, find(grid, "A")[1])


@pytest.mark.parametrize(("width", "height"), [(40, 12), (78, 22)])
def test_lines_fit_with_robot_route_and_panel(width: int, height: int) -> None:
    tmap = carleton()
    ids = list(tmap.junctions)
    route = plan(tmap, ids[0], ids[-1])
    xs = [position(tmap, jid)[0] for jid in ids]
    ys = [position(tmap, jid)[1] for jid in ids]
    robots = [None, position(tmap, ids[3]), (min(xs) - 500, max(ys) + 500), (max(xs) + 1, min(ys) - 1)]
    for robot in robots:
        full = draw(tmap, route, width=width, height=height, robot=robot)
        panel = draw(tmap, route, width=width, height=height, robot=robot, grid_only=True)
        assert max(len(line) for line in full.splitlines()) <= width
        assert max(len(line) for line in panel.splitlines()) <= width
        assert len(panel.splitlines()) <= height
        assert all(len(line) <= width for line in legend(tmap, width))


def test_grid_only_is_the_drawing_without_legend_or_route() -> None:
    tmap = placed_map()
    route = plan(tmap, "mail", "lib")
    full = draw(tmap, route, robot=(15.0, 0.0))
    panel = draw(tmap, route, robot=(15.0, 0.0), grid_only=True)
    grid, below = grid_and_legend(full)
    assert panel.splitlines() == grid
    assert below == [*legend(tmap), "route mail → j2 → j4 → lib, 80 m"]
    assert "" not in panel.splitlines() and "route" not in panel
    assert not any(name in panel for name in ("Mail room", "Tory", "Library"))
    assert legend(tmap, 30) == grid_and_legend(draw(tmap, width=30))[1]
    assert legend(TunnelMap()) == []


def test_grid_only_of_a_map_without_positions_is_its_listing() -> None:
    tmap = unplaced_map()
    route = plan(tmap, "1", "4")
    assert draw(tmap, route, grid_only=True) == draw(tmap)
    assert draw(tmap, robot=(0.0, 0.0)) == draw(tmap)  # nowhere to show the robot


def test_route_of_one_junction_robot_at_its_destination() -> None:
    tmap = placed_map()
    route = plan(tmap, "j4", "j4")
    assert route.path == ("j4",)
    text = draw(tmap, route, robot=position(tmap, "j4"))
    grid, below = grid_and_legend(text)
    assert ROUTE_CHAR not in text
    assert below[-1] == "route j4, 0 m"
    dc, dr = find(grid, "D")
    assert robot_at(grid) == (dc + 1, dr)
    assert draw(tmap, route, grid_only=True) == draw(tmap, grid_only=True)


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)])
def test_robot_position_must_be_finite(bad: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match="not finite"):
        draw(placed_map(), robot=bad)
