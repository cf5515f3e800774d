"""Cheap strategies for near-valid text: Hypothesis draws bytes (about 1 ms an example, where
nested lists of one_of cost several), and each byte picks a token from a table of cells,
separators, newlines and whole rows. Shrinking still works, on the bytes."""

from __future__ import annotations

from collections.abc import Sequence

from hypothesis import strategies as st

#: Numbers of every shape a person or a broken script types, and words that are not numbers.
NUMBERS = (
    "0", "1", "-1", "0.1", "2.5", "10", "-70", "-90", "-127", "-128", "1e400", "-1e400", "1e-320",
    "nan", "inf", "-inf", "-0", "0x10", "1_000", "٣", "１", "1,5", "", " ", "+3", ".5", "5.",
    "9" * 40, "1e308", "4.9e-324",
)  # fmt: skip
#: Bytes no hand-typed file should hold, but files do.
ODD = ('"', "'", "\x00", "\ufeff", "\x1b[2J", "\ud800", "\u2028", "\x0b", "\x1c", "\x85", "é", "#")
SEPARATORS = (",", ";", "\t", ", ", " ")
NEWLINES = ("\n", "\r\n", "\r")


def token_text(tokens: Sequence[str], max_tokens: int = 60) -> st.SearchStrategy[str]:
    """Text made of up to ``max_tokens`` tokens from ``tokens``."""
    table = tuple(tokens)
    return st.binary(max_size=max_tokens).map(lambda raw: "".join(table[b % len(table)] for b in raw))


def encoded(text: st.SearchStrategy[str]) -> st.SearchStrategy[bytes]:
    """``text`` as UTF-8, a lone surrogate kept as the bytes a broken writer would leave."""
    return text.map(lambda t: t.encode("utf-8", "surrogatepass"))
