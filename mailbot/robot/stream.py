"""Framing of the Create 2 sensor stream (opcode 148).

Every 15 ms the robot sends ``[19][N][id1][data1…][id2][data2…]…[checksum]``: N counts the bytes
between itself and the checksum, and the checksum makes all the frame's bytes sum to 0 mod 256.
``StreamParser`` turns a byte stream that may be cut anywhere, start mid-frame, or carry line noise
into the frames' decoded values, and never hands out a frame it has not verified.

What a frame must pass: header 19; N equal to what the requested packets need; the ids exactly the
requested ones, in order; the checksum; and — unless ``confirm`` is off — the start of the next
frame (a 19, then not a second 19) right after it. The last test exists because the checksum is an
8-bit sum: a byte lost or gained in the last packet can leave a shifted frame whose sum still comes
out right, and what follows such a frame is never a fresh header. With it, any one changed, lost or
extra byte in a frame or in the next frame's first two bytes is caught (for packet lists whose N is
not itself 19); two errors in one frame that cancel in the sum are not, one time in 256.

When a candidate fails, the parser steps one byte past its 19 and searches again, so a 19 inside
the data costs at most that candidate and a real header is never skipped. A frame waiting for
confirmation is released by ``flush()`` when the caller knows the line went quiet after it: the
robot pauses between frames, while a shifted frame end is followed at once by more bytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from mailbot.robot import packets

HEADER = 19


def checksum(body: bytes) -> int:
    """The byte that makes ``body`` plus itself sum to 0 mod 256."""
    return -sum(body) & 0xFF


def build_frame(ids: Sequence[int], values: Mapping[int, int]) -> bytes:
    """One stream frame as the robot sends it (for the emulator and tests)."""
    packets.expand(ids)  # unknown or repeated packets
    body = b"".join(bytes([pid]) + packets.encode_packets([pid], values) for pid in ids)
    frame = bytes([HEADER, len(body)]) + body
    return frame + bytes([checksum(frame)])


class StreamParser:
    """Incremental parser for one requested packet list.

    Counters: ``frames`` delivered; ``corrupt`` candidates that failed the length, id or checksum
    test; ``unconfirmed`` frames that passed those but were not followed by a next header;
    ``skipped_bytes`` bytes thrown away outside delivered frames. Bytes fed are always accounted
    for: skipped, in a delivered frame, or still ``pending``.
    """

    def __init__(self, ids: Sequence[int], *, confirm: bool = True) -> None:
        self.ids = tuple(ids)
        if not self.ids:
            raise ValueError("a stream needs at least one packet id")
        packets.expand(self.ids)  # unknown or repeated packets
        self.confirm = confirm
        # (offset of the id byte, id) and (offset, packet, size, signed) of each value, frame-relative
        self._id_at: list[tuple[int, int]] = []
        self._fields: list[tuple[int, int, int, bool]] = []
        offset = 2
        for pid in self.ids:
            self._id_at.append((offset, pid))
            offset += 1
            for member in packets.expand([pid]):
                spec = packets.PACKETS[member]
                self._fields.append((offset, member, spec.size, spec.signed))
                offset += spec.size
        self.n_bytes = offset - 2  # at most 132: packets 7–58 once each, with their ids
        self.frame_length = offset + 1
        self._buf = bytearray()
        self.frames = 0
        self.corrupt = 0
        self.unconfirmed = 0
        self.skipped_bytes = 0

    @property
    def pending(self) -> int:
        """Bytes held back: a partial frame, or a whole one awaiting confirmation."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget held bytes (after a reconnect); they count as skipped."""
        self.skipped_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[dict[int, int]]:
        """Decoded values of every frame completed and verified by ``data``, in stream order."""
        buf = self._buf
        buf += data
        out: list[dict[int, int]] = []
        while True:
            start = buf.find(HEADER)
            if start < 0:
                self._skip(len(buf))
                return out
            self._skip(start)
            verdict = self._judge()
            if verdict is None:
                return out  # wait for more bytes
            if verdict:
                out.append(self._take())
            else:
                self._skip(1)  # resync from the byte after this false header

    def flush(self) -> list[dict[int, int]]:
        """Release a verified frame that is the last thing received, when the line has gone quiet."""
        length = self.frame_length
        if len(self._buf) == length and self._buf[0] == HEADER and self._whole_frame_ok():
            return [self._take()]
        return []

    # ------------------------------------------------------------------ internals

    def _skip(self, count: int) -> None:
        if count:
            self.skipped_bytes += count
            del self._buf[:count]

    def _judge(self) -> bool | None:
        """Whether the candidate at buf[0] (a 19) is a good frame; None while undecided.

        Each failure is decided on the earliest byte that shows it, so a false header in the
        data is dropped as soon as its count or first id is wrong.
        """
        buf, length = self._buf, self.frame_length
        if len(buf) >= 2 and buf[1] != self.n_bytes:
            self.corrupt += 1
            return False
        for offset, pid in self._id_at:
            if offset >= len(buf):
                return None
            if buf[offset] != pid:
                self.corrupt += 1
                return False
        if len(buf) < length:
            return None
        if sum(buf[:length]) & 0xFF:
            self.corrupt += 1
            return False
        if not self.confirm:
            return True
        if len(buf) < length + 2:
            return None
        if self._starts_next_frame(buf[length], buf[length + 1]):
            return True
        self.unconfirmed += 1
        return False

    def _whole_frame_ok(self) -> bool:
        buf = self._buf
        return (
            buf[1] == self.n_bytes
            and all(buf[offset] == pid for offset, pid in self._id_at)
            and not sum(buf[: self.frame_length]) & 0xFF
        )

    def _starts_next_frame(self, first: int, second: int) -> bool:
        """A header, then a count byte rather than a second 19: a frame end one byte early shows
        the old checksum and then the next header (19, 19), one byte late the next frame's count
        and first id. A list whose N is 19 can only ask for the count, which is weaker."""
        if first != HEADER:
            return False
        return second == HEADER if self.n_bytes == HEADER else second != HEADER

    def _take(self) -> dict[int, int]:
        buf = self._buf
        values = {
            pid: int.from_bytes(buf[offset : offset + size], "big", signed=signed)
            for offset, pid, size, signed in self._fields
        }
        del buf[: self.frame_length]
        self.frames += 1
        return values
