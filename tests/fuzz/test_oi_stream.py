"""The driver's decoder of the Create 2's sensor stream (mailbot/robot/stream.py): any bytes
are accounted for and never raise; a corrupted stream never yields a frame that was not sent."""

from __future__ import annotations

import itertools

from hypothesis import given
from hypothesis import strategies as st

from mailbot.robot import oi, packets
from mailbot.robot.stream import HEADER, StreamParser
from tests.fuzz.conftest import FUZZ, fewer
from tests.robot.test_stream import ID_LISTS, accounted, frame_from_data, is_subsequence, parse_all


def chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    edges = [0, *sorted(c % (len(data) + 1) for c in cuts), len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


@FUZZ
@given(
    st.binary(max_size=600),
    st.lists(st.integers(0, 600), max_size=8),
    st.sampled_from(ID_LISTS),
    st.booleans(),
)
def test_never_raises_and_accounts_for_every_byte(
    data: bytes, cuts: list[int], ids: tuple[int, ...], confirm: bool
) -> None:
    chunks = chunked(data, cuts)
    parser = StreamParser(ids, confirm=confirm)
    parse_all(parser, chunks)
    assert accounted(parser, sum(map(len, chunks)))


@st.composite
def corrupted_streams(
    draw: st.DrawFn,
) -> tuple[tuple[int, ...], list[dict[int, int]], list[bool], list[bytes]]:
    """Valid frames with at most one flip, drop or insertion per frame, never in two frames in a
    row (the checksum's promise covers one error in a frame and its next header); which frames
    stayed intact (with the next frame's first two bytes); and the stream cut into chunks."""
    ids = draw(st.sampled_from(ID_LISTS))
    size = sum(packets.packet_size(p) for p in ids)
    frames = [
        frame_from_data(ids, d) for d in draw(st.lists(st.binary(min_size=size, max_size=size), max_size=25))
    ]
    length = oi.stream_frame_bytes(ids)
    tail = frames[0][0][draw(st.integers(1, length)) :] if frames else b""  # start mid-frame
    events: dict[int, tuple[str, int]] = {}
    previous = False
    for i in range(len(frames)):
        event = draw(
            st.none()
            | st.tuples(
                st.sampled_from(["xor", "set", "drop", "insert"]),
                st.integers(0, length - 1),
                st.integers(1, 255) | st.just(HEADER),
            )
        )
        if event is not None and not previous:
            kind, where, value = event
            events[len(tail) + i * length + where] = (kind, value)
        previous = event is not None and not previous
    stream = bytearray(tail + b"".join(f for f, _ in frames))
    for position in sorted(events, reverse=True):
        kind, value = events[position]
        if kind == "xor":
            stream[position] ^= value
        elif kind == "set":
            stream[position] = value
        elif kind == "drop":
            del stream[position]
        else:
            stream.insert(position, value)
    starts = [len(tail) + i * length for i in range(len(frames))]
    intact = [not any(s <= p < s + length + 2 for p in events) for s in starts]
    cuts = sorted(draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    chunks = [bytes(stream[a:b]) for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    return ids, [v for _, v in frames], intact, chunks


@fewer(10)  # 25 ms each: whole frames and their faults
@given(corrupted_streams(), st.booleans())
def test_corruption_never_yields_a_frame_that_was_not_sent(
    case: tuple[tuple[int, ...], list[dict[int, int]], list[bool], list[bytes]], quiet_between_chunks: bool
) -> None:
    ids, sent, intact, chunks = case
    parser = StreamParser(ids)
    found: list[dict[int, int]] = []
    for chunk in chunks:
        found.extend(parser.feed(chunk))
        if quiet_between_chunks:
            found.extend(parser.flush())
    found.extend(parser.flush())
    assert is_subsequence(found, sent)
    # A frame no error touched, nor its successor's header and count, is always delivered.
    assert is_subsequence([v for v, ok in zip(sent, intact, strict=True) if ok], found)
    assert accounted(parser, sum(map(len, chunks)))
