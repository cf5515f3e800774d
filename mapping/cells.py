"""What a cell of a hand-typed CSV may hold as a number: shared by the map files and the
calibration files, and light to import (no map model behind it)."""

from __future__ import annotations

import re

#: A number cell: plain decimal, ASCII digits, optional exponent. Python's ``float`` also takes
#: ``1_000``, ``١٢``, ``nan`` and ``infinity``, none of which a person typing a file means as a number.
NUMBER_PATTERN = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
