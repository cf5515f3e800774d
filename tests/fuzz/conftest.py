"""The fuzz suite: property-based tests of every parser and decoder that takes outside bytes.

The property for each is the same: a domain error with a clear message (``UserError`` and its
kin, or the parser's documented rejection), or a valid result; never another exception, never a
hang. Each test runs ``EXAMPLES`` examples (``MAILBOT_FUZZ_EXAMPLES``, 2000 by default; ``make
test-fast`` runs 100). ``make fuzz`` runs the suite alone and prints its size and time.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

#: Examples per property.
EXAMPLES = int(os.environ.get("MAILBOT_FUZZ_EXAMPLES", "2000"))

#: What every fuzz test uses: no per-example deadline (a shared CI machine stalls), no database
#: of failures kept between runs (a clean clone behaves as CI does), derandomised so that a run is
#: a function of the code (the suite's determinism rule), and too_slow not an error for parsers
#: whose inputs are built in several steps.
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def fewer(divisor: int) -> settings:
    """``FUZZ`` with ``EXAMPLES // divisor`` examples (at least 10), for a property whose every
    example is costly (a file written, whole frames built)."""
    return settings(FUZZ, max_examples=max(EXAMPLES // divisor, 10))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if item.path.is_relative_to(here):
            item.add_marker(pytest.mark.fuzz)
