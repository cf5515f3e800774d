"""The Create 2 link's two safety figures (issue 6), against the OI emulator on a real pty.

    python -m benchmarks.robot_link corruption [--frames 20000] [--rate 0.01] [--seed 0] [--json]
    python -m benchmarks.robot_link stop [--trials 20] [--json]

``corruption``: the emulator streams the base sensors with ``rate`` of its bytes XORed with a
random value; the real ``Create2`` driver reads the pty. It reports the frames sent, those that
arrived undamaged (no corrupted byte), those the driver decoded, and the decoded frames whose
values differ from what was sent ("acted on wrongly"); the emulator keeps every clean frame it
sent, so each decoded frame is checked against them.

``stop``: the driver drives at 0.2 m/s on the runner's 15 ms loop, then (a) the command flow stops
(reads go on, ``drive`` is no longer called), or (b) the robot's stream stops (the emulator goes
silent, the loop keeps commanding). Each trial times from the last command, or from the last
frame sent, to the moment the emulator's wheels are commanded to zero.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mailbot.clock import MonotonicClock, SimClock
from mailbot.messages import DriveCommand
from mailbot.robot import packets
from mailbot.robot.consistency import ConsistencyGate
from mailbot.robot.create2 import Create2
from mailbot.robot.stream import StreamParser
from mailbot.sim.emulator import Faults, OiEmulator
from mailbot.sim.robot import SensorNoise
from mailbot.sim.station import robot_at_station
from mapping import store

PERIOD_S = 0.015
FORWARD = DriveCommand(0.2, 0.0)


def _emulator(clock: MonotonicClock | SimClock, faults: Faults | None = None, seed: int = 0) -> OiEmulator:
    tmap = store.load("carleton").require_valid()
    robot = robot_at_station(tmap, "UC", seed=seed, clock=clock, noise=SensorNoise.NOMINAL)
    return OiEmulator(robot, faults=faults, rng=np.random.default_rng(seed + 1))


class RecordingParser(StreamParser):
    """The driver's parser, keeping every frame it hands out (the driver keeps the newest)."""

    def __init__(self, ids: tuple[int, ...]) -> None:
        super().__init__(ids)
        self.decoded: list[dict[int, int]] = []

    def feed(self, data: bytes) -> list[dict[int, int]]:
        out = super().feed(data)
        self.decoded += out
        return out

    def flush(self) -> list[dict[int, int]]:
        out = super().flush()
        self.decoded += out
        return out


class RecordingGate(ConsistencyGate):
    """The driver's consistency gate, keeping every frame it lets through (the frames acted on)."""

    def __init__(self) -> None:
        super().__init__()
        self.committed: list[dict[int, int]] = []

    def offer(self, values: dict[int, int], t: float) -> dict[int, int] | None:
        chosen = super().offer(values, t)
        if chosen is not None:
            self.committed.append(chosen)
        return chosen


@dataclass(frozen=True, slots=True)
class RecordingFaults(Faults):
    """The emulator's line faults, noting which frames they damaged."""

    damaged: list[bool] = field(default_factory=list)

    def __post_init__(self) -> None:
        Faults(self.corrupt, self.drop, self.insert)  # the probabilities' own checks

    def apply(self, data: bytes, rng: np.random.Generator) -> bytes:
        out = Faults.apply(self, data, rng)  # not super(): a slots dataclass is a new class
        self.damaged.append(out != data)
        return out


def corruption(frames: int, rate: float, seed: int) -> dict[str, float | int]:
    """Stepped on a simulated clock (no sleeping): the emulator writes each tick's frame, the
    driver reads the pty after each, so nothing is lost to scheduling."""
    clock = SimClock()
    faults = RecordingFaults(corrupt=rate)
    emulator = _emulator(clock, faults, seed)
    emulator.sent_frames = deque(maxlen=None)
    driver = Create2(emulator.device, clock=clock)
    driver.connect()
    recorder = RecordingParser(packets.BASE_SENSOR_IDS)
    gate = RecordingGate()
    driver.parser, driver.gate = recorder, gate
    try:
        emulator.step()  # Start, Full, Stream arrive; frames follow from the next tick
        for _ in range(frames):
            emulator.step()
            driver.service()
        emulator.step()
        driver.service()
    finally:
        driver.close()
        emulator.close()
    clean = StreamParser(packets.BASE_SENSOR_IDS)
    sent = [values for frame in emulator.sent_frames for values in clean.feed(frame)]
    sent_keys = {_key(v) for v in sent}
    decoded = recorder.decoded
    wrong = sum(_key(v) not in sent_keys for v in decoded)
    acted_wrongly = sum(_key(v) not in sent_keys for v in gate.committed)
    undamaged = faults.damaged.count(False)
    return {
        "frames_sent": len(sent),
        "frame_bytes": clean.frame_length,
        "byte_corruption": rate,
        "undamaged_frames": undamaged,
        "undamaged_share": round(undamaged / len(sent), 4),
        "decoded": len(decoded),
        "decoded_share_of_sent": round(len(decoded) / len(sent), 4),
        "decoded_share_of_undamaged": round((len(decoded) - wrong) / undamaged, 4),
        "passed_checksum_wrongly": wrong,
        "held_by_consistency": gate.held,
        "acted_on": len(gate.committed),
        "acted_on_wrongly": acted_wrongly,
    }


def _key(values: dict[int, int]) -> tuple[tuple[int, int], ...]:
    return tuple(sorted(values.items()))


def _wheels_zero(emulator: OiEmulator) -> bool:
    return tuple(emulator._requested[2:]) == (0, 0)


def stop_latency(trials: int) -> dict[str, object]:
    results: dict[str, list[float]] = {"command_flow": [], "stream": []}
    clock = MonotonicClock()
    emulator = _emulator(clock)
    emulator.start()
    try:
        for case in ("command_flow", "stream"):
            for _ in range(trials):
                driver = Create2(emulator.device, clock=clock)
                driver.connect()
                tick = clock.now()
                for _ in range(20):  # 0.3 s at 0.2 m/s
                    driver.drive(FORWARD)
                    driver.read()
                    tick += PERIOD_S
                    clock.sleep_until(tick)
                assert not _wheels_zero(emulator)
                if case == "stream":
                    emulator.silence()
                    driver.read()  # what was already on its way
                    started = driver._fresh_t  # the last frame the driver received
                else:
                    driver.drive(FORWARD)  # the last command
                    started = clock.now()
                # The loop goes on at 15 ms; the emulator's wheels are watched every millisecond.
                while not _wheels_zero(emulator):
                    if clock.now() >= tick:
                        if case == "stream":
                            driver.drive(FORWARD)
                        driver.read()
                        tick += PERIOD_S
                    if clock.now() - started > 2.0:
                        raise RuntimeError(f"{case}: the wheels did not stop within 2 s")
                    time.sleep(0.001)
                results[case].append(clock.now() - started)
                emulator.resume()
                driver.close()
                time.sleep(0.05)
    finally:
        emulator.close()
    return {
        case: {
            "trials": len(values),
            "median_ms": round(1000 * statistics.median(values), 1),
            "max_ms": round(1000 * max(values), 1),
        }
        for case, values in results.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    kinds = parser.add_subparsers(dest="kind", required=True)
    c = kinds.add_parser("corruption")
    c.add_argument("--frames", type=int, default=20_000)
    c.add_argument("--rate", type=float, default=0.01)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--json", action="store_true")
    s = kinds.add_parser("stop")
    s.add_argument("--trials", type=int, default=20)
    s.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = (
        corruption(args.frames, args.rate, args.seed)
        if args.kind == "corruption"
        else stop_latency(args.trials)
    )
    if args.json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        print(f"{key:>28}: {value}")


if __name__ == "__main__":
    main()
