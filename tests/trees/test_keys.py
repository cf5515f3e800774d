"""trees/keys.py held against the tree and the runner that use it: each key's declared writers are
the ones whose clients register it, every registered key is declared, every declared key is used,
and the start of a run writes every key the runner does not write each tick."""

from __future__ import annotations

import re
import uuid
from pathlib import Path
from typing import Any

import py_trees
import pytest
from py_trees.blackboard import Blackboard

from mailbot.config import Config
from mailbot.messages import DriveCommand, OiMode
from mailbot.perception.localiser import Localiser
from mailbot.perception.pipeline import Perception
from mailbot.runner import Runner
from mapping.planner import plan
from trees import keys
from trees.context import TreeContext
from trees.root import create_root

#: The root's subtrees, by the name of the node at the head of each, as keys.py names the writers:
#: a behaviour belongs to the innermost of these above it (or to itself, when it is one).
SUBTREES = {
    "Safety": "safety",
    "CollisionRecovery": "collision recovery",
    "Battery": "battery",
    "Delivery": "delivery",
    "TrackRoute": "route tracking",
    "Undock": "undock",
    "Docking": "docking",
    "Intersection": "intersection",
    "WallFollow": "wall follow",
    "Idle": "idle",
}
#: What the runner writes every tick, and so has no start-of-run value.
PER_TICK = (keys.FRAME, keys.PERCEPTION, keys.POSE, keys.NOW, keys.ESTOP)


def subtree_of(node: py_trees.behaviour.Behaviour) -> str:
    at: py_trees.behaviour.Behaviour | None = node
    while at is not None:
        if at.name in SUBTREES:
            return SUBTREES[at.name]
        at = at.parent
    raise AssertionError(f"{node.name} is under none of the subtrees {sorted(SUBTREES)}")


def build(ctx: TreeContext) -> tuple[py_trees.behaviour.Behaviour, dict[uuid.UUID, str]]:
    """The whole tree and the runner, on a clean blackboard; each client's owner by its id."""
    root = create_root(ctx)
    config = Config()
    # No robot and no clock: nothing is ticked, only the runner's client is wanted.
    runner = Runner(
        None,
        None,
        Perception(config, {}),
        Localiser(ctx.geometry, config),
        py_trees.trees.BehaviourTree(root),
        ctx.map,
    )
    owners = {client.id(): subtree_of(node) for node in root.iterate() for client in node.blackboards}
    owners[runner._bb.id()] = "runner"
    return root, owners


def test_every_client_is_attached_to_a_behaviour_or_is_the_runners(ctx: TreeContext) -> None:
    root, owners = build(ctx)
    assert set(Blackboard.clients) == set(owners)
    for node in root.iterate():
        assert [client.name for client in node.blackboards] in ([], [node.name]), node.name
    assert [name for name in Blackboard.clients.values() if name == "runner"] == ["runner"]


def test_declared_writers_are_the_registered_ones(ctx: TreeContext) -> None:
    _, owners = build(ctx)
    derived = {
        path: {owners[writer] for writer in meta.write | meta.exclusive}
        for path, meta in Blackboard.metadata.items()
    }
    declared = {key.path: set(key.writers) for key in keys.ALL}
    wrong = {
        path: {"declared": sorted(declared[path]), "registered": sorted(derived.get(path, set()))}
        for path in declared
        if declared[path] != derived.get(path, set())
    }
    assert wrong == {}
    for key in keys.ALL:
        assert len(set(key.writers)) == len(key.writers), key.path
        assert set(key.writers) <= {*SUBTREES.values(), "runner"}, key.path


def test_every_registered_key_is_declared_and_every_declared_key_is_used(ctx: TreeContext) -> None:
    build(ctx)
    paths = {key.path for key in keys.ALL}
    assert set(Blackboard.metadata) <= paths
    unused = [
        key.path
        for key in keys.ALL
        if key.path not in Blackboard.metadata
        or not (Blackboard.metadata[key.path].read or Blackboard.metadata[key.path].write)
    ]
    assert unused == []


def test_all_holds_every_key_once_with_its_annotated_type() -> None:
    declared = {name: value for name, value in vars(keys).items() if isinstance(value, keys.Key)}
    assert sorted(declared.values(), key=lambda k: k.path) == sorted(keys.ALL, key=lambda k: k.path)
    assert len({key.path for key in keys.ALL}) == len(keys.ALL)
    for name, key in declared.items():
        assert keys.__annotations__[name] == f"Key[{key.kind}]", name


def test_reset_starts_every_key_but_the_per_tick_inputs(ctx: TreeContext) -> None:
    route = plan(ctx.map, "W", "E")
    keys.reset(route, 0.3)
    started = set(Blackboard.storage)
    assert started == {key.path for key in keys.ALL} - {key.path for key in PER_TICK}
    bb = keys.client("test", read=keys.ALL)
    expected: dict[keys.Key[Any], Any] = {
        keys.ROUTE: route,
        keys.LEG: 0,
        keys.MAX_SPEED: 0.3,
        keys.DOCK_AT_END: True,
        keys.MODE: OiMode.FULL,
        keys.COMMAND: DriveCommand(),
        keys.JUNCTIONS: [],
        keys.BUMPS: [],
    }
    for key in keys.ALL:
        if key not in PER_TICK:
            assert keys.get(bb, key) == expected.get(key), key.path
    reports = keys.get(bb, keys.JUNCTIONS)
    keys.reset(route, 0.3)
    assert keys.get(bb, keys.JUNCTIONS) is not reports  # a fresh list each run


def test_get_needs_the_key_unless_given_a_default() -> None:
    bb = keys.client("test", read=(keys.FRAME,))
    with pytest.raises(KeyError):
        keys.get(bb, keys.FRAME)
    assert keys.get(bb, keys.FRAME, None) is None


@pytest.mark.parametrize(
    ("outcome", "text"),
    [
        (keys.Outcome(True, keys.OutcomeReason.DELIVERED), "delivered"),
        (keys.Outcome(True, keys.OutcomeReason.DOCKED), "docked"),
        (keys.Outcome(False, keys.OutcomeReason.COULD_NOT_DOCK), "could not dock"),
        (
            keys.Outcome(False, keys.OutcomeReason.STUCK, "7 collisions in 60 s"),
            "stuck: 7 collisions in 60 s",
        ),
        (
            keys.Outcome(False, keys.OutcomeReason.NO_ROUTE, "E: no route from 'E' to 'X'"),
            "no route on from E: no route from 'E' to 'X'",
        ),
        (keys.Outcome(False, keys.OutcomeReason.TIMEOUT), "timeout"),
    ],
)
def test_outcome_text_is_the_reason_as_reported(outcome: keys.Outcome, text: str) -> None:
    assert outcome.text == str(outcome) == text
    assert text.startswith(outcome.reason)  # the reason kind, still a string


def keys_table() -> str:
    """The keys as docs/architecture.md tabulates them."""
    rows = ["| key | type | written by | what it holds |", "|---|---|---|---|"]
    for key in sorted(keys.ALL, key=lambda k: k.path):
        kind = key.kind.replace("|", "\\|")
        rows.append(f"| `{key.path}` | `{kind}` | {', '.join(key.writers) or '(reset only)'} | {key.doc} |")
    return "\n".join(rows)


def test_the_architecture_doc_tabulates_the_keys_as_declared() -> None:
    doc = Path(__file__).resolve().parents[2] / "docs" / "architecture.md"
    found = re.search(r"<!-- keys-table -->\n(.*?)\n<!-- /keys-table -->", doc.read_text(), re.S)
    assert found is not None, f"{doc}: no keys-table block"
    assert found.group(1) == keys_table(), (
        f"docs/architecture.md's key table is stale; it should be:\n{keys_table()}"
    )
