"""A stand-in for the robot the lineage's nodes touch: set ADC ranges and bumpers, see commands."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from mailbot.lineage.ir import RAW_FIT_B, RAW_FIT_K
from mailbot.messages import DriveCommand


def raw_for(distance_m: float) -> int:
    """The ADS1115 code the lineage's fit reads as ``distance_m``."""
    return round((distance_m * 100 / RAW_FIT_K) ** (1 / RAW_FIT_B))


@dataclass
class FakeIO:
    ranges_m: list[float] = field(default_factory=lambda: [0.16, 0.15])
    bump: str = "unpressed"
    now: float = 0.0
    commands: list[tuple[float, DriveCommand]] = field(default_factory=list)
    reads: list[tuple[float, int]] = field(default_factory=list)

    def adc(self, channel: int) -> int:
        self.reads.append((self.now, channel))
        return raw_for(self.ranges_m[channel])

    def bumper(self) -> str:
        return self.bump

    def cmd_vel(self, command: DriveCommand) -> None:
        self.commands.append((self.now, command))


@pytest.fixture
def io() -> FakeIO:
    return FakeIO()


def run_until(controller: object, io: FakeIO, t_end: float, step: float = 0.015) -> None:
    """Tick ``controller`` every frame from io.now to ``t_end``."""
    while io.now < t_end - 1e-9:
        io.now = round(io.now + step, 6)
        controller.tick(io.now, io)  # type: ignore[attr-defined]


def run_readings(controller: object, io: FakeIO, n: int, step: float = 0.015) -> None:
    """Tick ``controller`` until its IR node has completed ``n`` more readings."""
    target = controller.readings + n  # type: ignore[attr-defined]
    while controller.readings < target:  # type: ignore[attr-defined]
        io.now = round(io.now + step, 6)
        controller.tick(io.now, io)  # type: ignore[attr-defined]
