"""The stream frame parser: the spec's example, cuts at any byte, resync, and line noise."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from mailbot.robot import oi, packets
from mailbot.robot.stream import StreamParser, build_frame, checksum

SPEC_EXAMPLE = bytes([19, 5, 29, 2, 25, 13, 0, 163])
BASE = packets.BASE_SENSOR_IDS
ID_LISTS: list[tuple[int, ...]] = [(29, 13), (7,), (13, 29), BASE, (43, 44, 106), (100,), (35, 19, 20)]


def frame_from_data(ids: Sequence[int], data: bytes) -> tuple[bytes, dict[int, int]]:
    """A frame whose packets carry ``data`` (all the ids' data bytes, back to back)."""
    values = packets.decode_packets(ids, data)
    return build_frame(ids, values), values


def random_frames(
    ids: Sequence[int], count: int, rng: np.random.Generator
) -> list[tuple[bytes, dict[int, int]]]:
    size = sum(packets.packet_size(p) for p in ids)
    return [frame_from_data(ids, rng.integers(0, 256, size, dtype=np.uint8).tobytes()) for _ in range(count)]


def parse_all(parser: StreamParser, chunks: Sequence[bytes]) -> list[dict[int, int]]:
    out: list[dict[int, int]] = []
    for chunk in chunks:
        out.extend(parser.feed(chunk))
    return out + parser.flush()


def is_subsequence(found: list[dict[int, int]], sent: list[dict[int, int]]) -> bool:
    it = iter(sent)
    return all(any(f == s for s in it) for f in found)


def accounted(parser: StreamParser, total: int) -> bool:
    return parser.skipped_bytes + parser.frames * parser.frame_length + parser.pending == total


# ------------------------------------------------------------------ the spec's example and framing


def test_the_specs_example_frame() -> None:
    assert sum(SPEC_EXAMPLE) % 256 == 0
    assert build_frame([29, 13], {29: 537, 13: 0}) == SPEC_EXAMPLE
    parser = StreamParser([29, 13])
    assert parser.frame_length == len(SPEC_EXAMPLE) and parser.n_bytes == 5
    # The spec prints 549 (0x0225) for this frame; its bytes 2, 25 are 0x0219 = 537.
    assert parser.feed(SPEC_EXAMPLE) == []  # held until the next header confirms it
    assert parser.feed(SPEC_EXAMPLE[:2]) == [{29: 537, 13: 0}]
    assert StreamParser([29, 13], confirm=False).feed(SPEC_EXAMPLE) == [{29: 537, 13: 0}]
    assert parser.pending == 2


def test_flush_releases_a_frame_the_line_went_quiet_after() -> None:
    parser = StreamParser([29, 13])
    assert parser.feed(SPEC_EXAMPLE) == []
    assert parser.flush() == [{29: 537, 13: 0}]
    assert parser.flush() == [] and parser.pending == 0
    assert parser.feed(SPEC_EXAMPLE[:-1]) == [] and parser.flush() == []  # incomplete: kept
    assert parser.pending == len(SPEC_EXAMPLE) - 1


def test_checksum_and_frame_bytes() -> None:
    frame = build_frame(
        BASE, {pid: 4000 if packets.PACKETS[pid].size == 2 else 1 for pid in packets.expand(BASE)}
    )
    assert len(frame) == oi.stream_frame_bytes(BASE) == StreamParser(BASE).frame_length == 57
    assert sum(frame) % 256 == 0 and frame[-1] == checksum(frame[:-1])


def test_groups_stream_as_one_id_and_decode_to_their_members() -> None:
    values = {pid: 0 for pid in range(7, 59)} | {43: -2, 58: 1}
    frame = build_frame([100], values)
    assert len(frame) == 84 and frame[:3] == bytes([19, 81, 100])
    assert StreamParser([100], confirm=False).feed(frame) == [values]


def test_parser_refuses_bad_packet_lists() -> None:
    with pytest.raises(ValueError, match="unknown sensor packet id 99"):
        StreamParser([7, 99])
    with pytest.raises(ValueError, match="at least one"):
        StreamParser([])
    with pytest.raises(ValueError, match="sensor packet 7 is asked for twice"):
        StreamParser([100, 1])


# ------------------------------------------------------------------ cuts, resync, corruption


def test_every_cut_decodes_the_same() -> None:
    frames = random_frames(BASE, 4, np.random.default_rng(1))
    stream = b"".join(f for f, _ in frames)
    sent = [v for _, v in frames]
    for cut in range(len(stream) + 1):
        assert parse_all(StreamParser(BASE), [stream[:cut], stream[cut:]]) == sent, cut
    assert parse_all(StreamParser(BASE), [bytes([b]) for b in stream]) == sent


def test_false_header_inside_data_resyncs() -> None:
    # Packet 29's data 0x13 0x05 looks like a header and count; starting the stream there must
    # cost nothing but the bytes before the next real frame.
    first, _ = frame_from_data([29, 13], bytes([0x13, 0x05, 7]))
    second, values = frame_from_data([29, 13], bytes([0x01, 0x02, 0]))
    parser = StreamParser([29, 13])
    found = parse_all(parser, [first[3:] + second])
    assert found == [values]
    assert parser.corrupt == 1 and parser.skipped_bytes == len(first) - 3
    assert accounted(parser, len(first) - 3 + len(second))


def test_bad_checksum_count_and_ids_are_corrupt() -> None:
    good, values = frame_from_data([29, 13], bytes([0, 200, 1]))
    bad_sum = good[:-1] + bytes([(good[-1] + 1) % 256])
    bad_count = bytes([19, 4]) + good[2:]
    swapped, _ = frame_from_data([13, 29], bytes([1, 0, 200]))
    for bad in (bad_sum, bad_count, swapped):
        parser = StreamParser([29, 13])
        assert parse_all(parser, [good, bad, good]) == [values, values], bad
        assert (parser.frames, parser.corrupt, parser.unconfirmed) == (2, 1, 0)


def test_a_shifted_frame_end_passing_the_checksum_is_caught_by_confirmation() -> None:
    # Inserting the checksum's own value into the last packet leaves a frame that sums to 0 but
    # carries a wrong value; dropping a 19 from the last packet does the same with the next header.
    frame, _ = frame_from_data([13, 29], bytes([0, 0x12, 0x34]))
    inserted = frame[:-2] + bytes([frame[-1]]) + frame[-2:]
    frame_19, _ = frame_from_data([13, 29], bytes([0, 0x12, 0x13]))
    dropped = frame_19[:-2] + frame_19[-1:]
    for broken, nxt in ((inserted, frame), (dropped, frame_19)):
        real = packets.decode_packets([13, 29], nxt[3:4] + nxt[5:7])
        fooled = StreamParser([13, 29], confirm=False).feed(broken + nxt[:1])
        assert len(fooled) == 1 and fooled[0] != real
        parser = StreamParser([13, 29])
        found = parse_all(parser, [broken + nxt + nxt])
        assert found == [real, real]
        assert parser.unconfirmed == 1


def corrupt_bytes(stream: bytes, rate: float, rng: np.random.Generator) -> tuple[bytes, np.ndarray]:
    """Each byte, with probability ``rate``: flipped to another value, dropped, or preceded by a
    stray byte, one kind in three. Returns the noisy stream and which original bytes were hit."""
    hit = rng.random(len(stream)) < rate
    kinds = rng.integers(0, 3, len(stream))
    out = bytearray()
    for i, byte in enumerate(stream):
        if not hit[i]:
            out.append(byte)
        elif kinds[i] == 0:
            out.append(byte ^ int(rng.integers(1, 256)))
        elif kinds[i] == 1:
            out += bytes([int(rng.integers(0, 256)), byte])
        # kinds[i] == 2: dropped
    return bytes(out), hit


def test_one_percent_of_bytes_corrupted() -> None:
    rng = np.random.default_rng(2024)
    frames = random_frames(BASE, 3000, rng)
    sent = [v for _, v in frames]
    length = len(frames[0][0])
    noisy, hit = corrupt_bytes(b"".join(f for f, _ in frames), 0.01, rng)
    per_frame = hit.reshape(len(frames), length).any(axis=1)
    intact = int((~per_frame).sum())
    chunks = [noisy[i : i + 64] for i in range(0, len(noisy), 64)]
    parser = StreamParser(BASE)
    found = parse_all(parser, chunks)
    sent_set = {tuple(v.values()) for v in sent}
    wrong = sum(tuple(f.values()) not in sent_set for f in found)
    # About 0.99^57 = 56 % of frames arrive untouched; at least 98 % of those are delivered
    # (the rest lose their confirmation to an error in the next frame's header).
    assert len(found) - wrong >= 0.98 * intact
    # Two errors in one frame pass an 8-bit checksum one time in 256: rare, but not never.
    assert wrong <= 0.002 * len(found)
    assert accounted(parser, len(noisy))
