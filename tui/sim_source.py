"""``mailbot dash --sim``: the service with a simulated robot, in this process, on its own thread.

The service is the one ``mailbot run --sim`` runs, on a ``LoopbackLink`` instead of a broker, with a
job file of its own in a temporary directory. Its clock is simulated, so the run is a function of
the seed; the thread paces it against the wall at ``speed`` times real time.
"""

from __future__ import annotations

import json
import logging
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from mailbot.config import Config
from mailbot.service.loopback import LoopbackLink
from mapping.model import TunnelMap
from tui.model import Incoming
from tui.sources import Inbox, request_ids

log = logging.getLogger("mailbot.dash")


class SimSource:
    def __init__(
        self,
        tmap: TunnelMap,
        config: Config,
        *,
        at: str,
        seed: int = 0,
        speed: float = 1.0,
        jobs_dir: Path | None = None,
    ) -> None:
        self.tmap = tmap
        self.config = config
        self.at = at
        self.seed = seed
        self.speed = speed
        self.robot_id = config.service.robot_id
        self.description = f"simulated {self.robot_id} at {speed:g}× (seed {seed})"
        self._jobs_dir = jobs_dir
        self._inbox: Inbox | None = None
        self._link: LoopbackLink | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_id = request_ids("dash")
        self.error: str | None = None

    def start(self, inbox: Inbox) -> None:
        self._inbox = inbox
        self._link = LoopbackLink(self.robot_id, self._deliver)
        self._thread = threading.Thread(target=self._run, name="mailbot-sim", daemon=True)
        self._thread.start()

    def send(self, robot: str, command: dict[str, Any]) -> str:
        request = self._next_id()
        if self._link is not None:
            self._link.submit(json.dumps({**command, "id": request}).encode())
        return request

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _deliver(self, topic: str, payload: bytes) -> None:
        if self._inbox is not None:
            self._inbox.put(Incoming(self.robot_id, topic, json.loads(payload), time.time()))

    def _run(self) -> None:
        from mailbot.clock import SimClock
        from mailbot.service.jobs import JobStore
        from mailbot.service.memory import Place
        from mailbot.service.service import Service
        from mailbot.sim.robot import SensorNoise
        from mailbot.sim.station import robot_at_station

        assert self._link is not None
        clock = SimClock()
        with tempfile.TemporaryDirectory(prefix="mailbot-dash-") as tmp:
            directory = self._jobs_dir or Path(tmp)
            try:
                sim = robot_at_station(
                    self.tmap,
                    self.at,
                    seed=self.seed,
                    clock=clock,
                    noise=SensorNoise("nominal"),
                    config=self.config,
                )
                with JobStore.open(directory / "jobs.sqlite") as jobs:
                    self._link.start()
                    service = Service(
                        sim,
                        clock,
                        self.config,
                        self.tmap,
                        jobs,
                        at=Place(station=self.at),
                        link=self._link,
                        ir_profile=sim.ir_profile,
                    )
                    started = time.monotonic()
                    while not self._stop.is_set():
                        service.step()
                        # Paced against the wall: the simulated clock may not run ahead of it.
                        ahead = clock.now() / self.speed - (time.monotonic() - started)
                        if ahead > 0:
                            self._stop.wait(ahead)
                    service.stop("dashboard closed")
                    self._link.close()
            except Exception as exc:  # shown on the dashboard, not lost with the thread
                log.exception("the simulated service stopped")
                self.error = str(exc)
                if self._inbox is not None:
                    self._inbox.put(
                        Incoming(
                            None,
                            "link",
                            {"online": False, "detail": f"simulator stopped: {exc}"},
                            time.time(),
                        )
                    )
