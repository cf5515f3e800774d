"""The layering docs/architecture.md promises: the robot's code never loads the simulator, and the
stack is assembled in one place."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: What runs on the Pi: the service, the tree, the hardware robot, the `mailbot run` verb.
ROBOT_MODULES = (
    "mailbot.service.service",
    "trees.root",
    "mailbot.robot.create2_robot",
    "mailbot.commands.run",
    "mailbot.stack",
)


def _loaded_after_import(modules: tuple[str, ...]) -> list[str]:
    code = (
        f"import sys\nfor name in {list(modules)!r}:\n    __import__(name)\n"
        "import json\nprint(json.dumps(sorted(sys.modules)))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True, timeout=120
    )
    loaded: list[str] = json.loads(done.stdout)
    return loaded


def test_the_robot_side_loads_no_simulator_module() -> None:
    loaded = _loaded_after_import(ROBOT_MODULES)
    simulator = [
        m for m in loaded if m == "mailbot.simulation" or m.startswith(("mailbot.sim.", "mailbot.bench"))
    ]
    assert "mailbot.sim" not in loaded
    assert simulator == []
    assert "trees.root" in loaded and "mailbot.service.service" in loaded  # the check saw them


def test_the_simulation_does_load_the_simulator() -> None:
    """The check above can fail: importing the simulation does pull ``mailbot.sim`` in."""
    assert "mailbot.sim.world" in _loaded_after_import(("mailbot.simulation",))


@pytest.mark.parametrize("constructor", ["Localiser(", "Runner("])
def test_the_stack_is_assembled_in_one_place(constructor: str) -> None:
    """Only ``mailbot/stack.py`` builds a localiser and a runner. (Tests, benchmarks and the
    tuner may build a part alone to measure it: the tuner drives perception and the wall-follow
    subtree without a localiser.)"""
    pattern = re.compile(rf"(?<![\w.]){re.escape(constructor)}")
    places = [
        f"{path.relative_to(ROOT)}:{number}"
        for package in ("mailbot", "trees")
        for path in sorted((ROOT / package).rglob("*.py"))
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if pattern.search(line) and not line.lstrip().startswith(("class ", "def ", "#"))
    ]
    assert places == [p for p in places if p.startswith("mailbot/stack.py:")]
    assert len(places) == 1
