"""The console the commands print their tables and bars to.

What they print is data: junction and station names from a map file, robot ids, a robot's
reasons, a path the user typed. A station named ``[/x]`` is text, so Rich markup is off; a
command that wants colour says so with a ``rich.text.Text`` style, never with markup.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console


def data_console(*, stderr: bool = False) -> Console:
    """A Rich console that prints every string as it is (no markup, no emoji codes)."""
    from rich.console import Console

    return Console(stderr=stderr, markup=False, emoji=False)
