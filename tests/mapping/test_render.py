"""Rendering maps to SVG and PNG: content, determinism, formats and failures."""

from __future__ import annotations

import re
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib
import matplotlib.image
import numpy as np
import pytest

from mapping import store
from mapping.errors import MapError
from mapping.model import Junction, Side, TunnelMap
from mapping.planner import plan
from mapping.render import BULK_JUNCTIONS, DPI, FIGSIZE_IN, render_map
from tests.conftest import lineage_file
from tests.mapping.sample_maps import placed_map, unplaced_map

SVG_TEXT = "{http://www.w3.org/2000/svg}text"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def svg_texts(path: Path) -> list[str]:
    root = ET.parse(path).getroot()
    return ["".join(element.itertext()) for element in root.iter(SVG_TEXT)]


def test_svg_has_every_junction_label_and_beacon(tmp_path: Path) -> None:
    tmap = placed_map()
    out = tmp_path / "map.svg"
    render_map(tmap, out, title="campus")
    texts = svg_texts(out)
    for junction in tmap.junctions.values():
        assert junction.label in texts
    for beacon in ("b1", "b2", "b3", "b4", "b5"):
        assert beacon in texts
    assert "99" in texts  # the side that leaves the mapped area
    assert any("campus" in t for t in texts)
    assert "x (m)" in texts
    assert not any("schematic" in t for t in texts)


def test_svg_with_route_writes_each_step_action(tmp_path: Path) -> None:
    tmap = placed_map()
    route = plan(tmap, "A", "E")
    assert [str(s.action) for s in route.steps] == ["straight", "left", "arrive"]
    out = tmp_path / "route.svg"
    render_map(tmap, out, route=route)
    texts = svg_texts(out)
    for step in route.steps:
        assert str(step.action) in texts
    assert "leave E" in texts
    assert any("route Mail room → Library, 80 m" in t for t in texts)
    assert "start" in texts and "destination" in texts


def test_svg_without_route_has_no_actions(tmp_path: Path) -> None:
    out = tmp_path / "map.svg"
    render_map(placed_map(), out)
    texts = svg_texts(out)
    assert not {"straight", "left", "arrive", "start"} & set(texts)


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".svg", ".png"])
def test_same_map_renders_to_same_bytes(tmp_path: Path, suffix: str) -> None:
    tmap = placed_map()
    route = plan(tmap, "A", "C")
    first, second = tmp_path / f"one{suffix}", tmp_path / f"two{suffix}"
    render_map(tmap, first, route=route)
    render_map(tmap, second, route=route)
    assert first.read_bytes() == second.read_bytes()


def test_svg_has_no_date(tmp_path: Path) -> None:
    out = tmp_path / "map.svg"
    render_map(placed_map(), out)
    assert b"<dc:date>" not in out.read_bytes()


def test_png_has_signature_and_figure_size(tmp_path: Path) -> None:
    out = tmp_path / "map.PNG"
    render_map(placed_map(), out)
    data = out.read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == (round(FIGSIZE_IN[0] * DPI), round(FIGSIZE_IN[1] * DPI))


def _reddish_pixels(path: Path) -> int:
    pixels = np.asarray(matplotlib.image.imread(path))[..., :3]
    red, green, blue = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    return int(np.count_nonzero((red > 0.75) & (green < 0.5) & (blue < 0.5)))


@pytest.mark.slow
def test_png_route_is_drawn(tmp_path: Path) -> None:
    tmap = placed_map()
    plain, routed = tmp_path / "plain.png", tmp_path / "routed.png"
    render_map(tmap, plain)
    render_map(tmap, routed, route=plan(tmap, "A", "E"))
    assert _reddish_pixels(routed) > _reddish_pixels(plain) + 2000


@pytest.mark.parametrize("name", ["map.pdf", "map", "map.svg.txt"])
def test_bad_suffix_raises_and_writes_nothing(tmp_path: Path, name: str) -> None:
    out = tmp_path / name
    with pytest.raises(MapError) as caught:
        render_map(placed_map(), out)
    message = str(caught.value)
    assert str(out) in message and ".svg" in message and ".png" in message
    assert list(tmp_path.iterdir()) == []


def test_missing_directory_is_a_one_line_map_error(tmp_path: Path) -> None:
    out = tmp_path / "absent" / "map.svg"
    with pytest.raises(MapError) as caught:
        render_map(placed_map(), out)
    assert len(caught.value.lines) == 1
    assert "absent" in caught.value.lines[0] and "does not exist" in caught.value.lines[0]
    assert not (tmp_path / "absent").exists()


def test_replaces_existing_file_and_leaves_no_temporaries(tmp_path: Path) -> None:
    out = tmp_path / "map.svg"
    out.write_text("old")
    render_map(placed_map(), out)
    assert out.read_bytes().lstrip().startswith(b"<?xml")
    assert [p.name for p in tmp_path.iterdir()] == ["map.svg"]


def test_render_leaves_global_settings_alone(tmp_path: Path) -> None:
    before = matplotlib.rcParams["svg.hashsalt"], matplotlib.rcParams["svg.fonttype"]
    render_map(placed_map(), tmp_path / "map.svg")
    assert (matplotlib.rcParams["svg.hashsalt"], matplotlib.rcParams["svg.fonttype"]) == before


def test_map_without_positions_renders_as_schematic(tmp_path: Path) -> None:
    tmap = unplaced_map()
    out = tmp_path / "lineage.svg"
    render_map(tmap, out, route=plan(tmap, "1", "4"), title="2021-22")
    texts = svg_texts(out)
    assert any("2021-22 — schematic (no positions)" in t for t in texts)
    for jid in tmap.junctions:
        assert jid in texts
    assert "25" in texts  # the edge of the mapped area
    assert {"N", "E", "S", "W"} <= set(texts)  # sides lettered on the hallways
    assert {"right", "arrive"} <= set(texts)
    assert "x (m)" not in texts


def test_partly_placed_map_says_how_many_lack_positions(tmp_path: Path) -> None:
    tmap = placed_map()
    tmap.update_junction(Junction("B", exits=tmap.junctions["B"].exits))
    out = tmp_path / "partial.svg"
    render_map(tmap, out)
    assert any("schematic (1 of 5 junctions have no position)" in t for t in svg_texts(out))


def test_schematic_renders_deterministically(tmp_path: Path) -> None:
    tmap = unplaced_map()
    render_map(tmap, tmp_path / "a.png")
    render_map(tmap, tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


def test_empty_and_disconnected_maps_render(tmp_path: Path) -> None:
    render_map(TunnelMap(), tmp_path / "empty.svg")
    assert "no junctions" in svg_texts(tmp_path / "empty.svg")
    tmap = unplaced_map()
    tmap.add_junction(Junction("lonely"))
    render_map(tmap, tmp_path / "apart.svg")
    assert "lonely" in svg_texts(tmp_path / "apart.svg")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["2021-22/map.csv", "2022-23/development_map.csv"])
def test_lineage_files_render(tmp_path: Path, name: str) -> None:
    source = lineage_file(name)
    tmap = store.load(source).map
    out = tmp_path / "lineage.svg"
    render_map(tmap, out)
    texts = svg_texts(out)
    assert any("schematic (no positions)" in t for t in texts)
    assert set(tmap.junctions) <= set(texts)


def _grid(side: int) -> TunnelMap:
    """side × side junctions 10 m apart, each with a beacon, every neighbour linked."""
    tmap = TunnelMap()
    for r in range(side):
        for c in range(side):
            tmap.add_junction(Junction(f"r{r}c{c}", position=(10.0 * c, 10.0 * r), station=(r + c) % 5 == 0))
    for r in range(side):
        for c in range(side):
            if c + 1 < side:
                tmap.link(
                    f"r{r}c{c}", Side.E, f"r{r}c{c + 1}", beacon=f"b{r}.{c + 1}", back_beacon=f"b{r}.{c}"
                )
            if r + 1 < side:
                tmap.link(
                    f"r{r}c{c}", Side.N, f"r{r + 1}c{c}", beacon=f"b{r + 1}.{c}", back_beacon=f"b{r}.{c}"
                )
    return tmap


def test_a_map_past_the_bulk_size_shows_the_labels_that_can_be_read_and_every_route_text(
    tmp_path: Path,
) -> None:
    """Past BULK_JUNCTIONS junctions, labels whose junctions crowd one already labelled are left
    out, so a big map renders in seconds (each text costs matplotlib milliseconds to lay out and
    draw) and stays legible; a route's actions and its ends are always shown."""
    side = 15
    assert side * side > BULK_JUNCTIONS
    tmap = _grid(side)
    route = plan(tmap, "r0c0", "r7c9")
    out = tmp_path / "big.svg"
    render_map(tmap, out, route=route, title="grid")
    texts = svg_texts(out)
    names = [t for t in texts if re.fullmatch(r"r\d+c\d+", t)]
    assert 10 < len(names) < side * side
    assert {"r0c0", "r7c9"} <= set(names)
    actions = [t for t in texts if t in {"straight", "left", "right", "arrive"} or t.startswith("leave ")]
    assert len(actions) == len(route.steps) + 1  # every step and the departure
    (head,) = [t for t in texts if t.startswith("grid")]
    counts = re.search(r"\((\d+) of (\d+) labels shown", head)
    assert counts is not None, head
    shown = int(counts.group(1))
    assert shown == len(names) + len(actions) + sum(1 for t in texts if re.fullmatch(r"b\d+\.\d+", t))
