"""The robot config: defaults, validation messages, and atomic updates."""

from __future__ import annotations

import dataclasses
import stat
from pathlib import Path

import pytest

from mailbot import config
from mailbot.config import BleConfig, Config, give_way_rank
from mailbot.errors import MailbotError
from tests.conftest import LINEAGE, REPO


def test_missing_file_means_defaults(tmp_path: Path) -> None:
    assert config.load(tmp_path / "none.toml") == Config()


def test_partial_tables_keep_the_other_defaults(tmp_path: Path) -> None:
    path = tmp_path / "mailbot.toml"
    path.write_text('[ir]\nprofile = "lineage"\n[ir.front]\nangle_deg = -60\n[ble]\nreception = 0.8\n')
    loaded = config.load(path)
    assert loaded.ir.profile == "lineage"
    assert loaded.ir.front.angle_deg == -60.0 and loaded.ir.front.x_m == Config().ir.front.x_m
    assert loaded.ble.reception == 0.8 and loaded.ble.path_loss_exponent == BleConfig().path_loss_exponent


def test_a_clearance_table_sets_its_keys_and_keeps_the_others(tmp_path: Path) -> None:
    path = tmp_path / "mailbot.toml"
    path.write_text("[clearance]\nreplan_after_s = 30\nstop_gap_m = 0.2\n")
    loaded = config.load(path).clearance
    assert (loaded.replan_after_s, loaded.stop_gap_m) == (30.0, 0.2)
    assert loaded.brake_mps2 == config.ClearanceConfig().brake_mps2


def test_a_slower_tree_holds_its_command_longer_and_brakes_earlier(tmp_path: Path) -> None:
    from mailbot.stack import tree_context
    from tests.trees.conftest import context

    path = tmp_path / "mailbot.toml"
    path.write_text("[loop]\ntree_every = 1\n")
    loaded = config.load(path)
    assert loaded.loop.tree_every == 1 and Config().loop.tree_every == 3
    # Every frame: 45 ms between the reading and the wheels; every third, two frames more.
    assert tree_context(context().map, loaded).clearance.latency_s == pytest.approx(0.045)
    assert tree_context(context().map, Config()).clearance.latency_s == pytest.approx(0.075)


def test_every_mistake_is_named(tmp_path: Path) -> None:
    path = tmp_path / "mailbot.toml"
    path.write_text('[ble]\nreception = "high"\nloudness = 3\n[ir.rear]\nx_m = true\n')
    with pytest.raises(MailbotError) as caught:
        config.load(path)
    known = ", ".join(f.name for f in dataclasses.fields(BleConfig))
    assert caught.value.lines == [
        f"{path}: [ble] reception: expected a number, not 'high'",
        f"{path}: [ble]: unknown key 'loudness' (known: {known})",
        f"{path}: [ir.rear] x_m: expected a number, not True",
    ]


def test_invalid_toml_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "mailbot.toml"
    path.write_text("[ble\n")
    with pytest.raises(MailbotError) as caught:
        config.load(path)
    assert len(caught.value.lines) == 1 and caught.value.lines[0].startswith(f"{path}: invalid TOML:")


def test_update_round_trips_and_keeps_other_sections(tmp_path: Path) -> None:
    path = tmp_path / "etc" / "mailbot.toml"
    path.parent.mkdir()
    path.write_text('[ir]\nprofile = "gp2y0a21"\n')
    updated = config.update(path, "ble", {"rssi_at_1m_dbm": -61.0, "path_loss_exponent": 2.2})
    assert updated.ble.rssi_at_1m_dbm == -61.0
    again = config.load(path)
    assert again == updated and again.ir.profile == "gp2y0a21"
    assert [p.name for p in path.parent.iterdir()] == ["mailbot.toml"]


def test_a_bad_update_writes_nothing(tmp_path: Path) -> None:
    path = tmp_path / "mailbot.toml"
    path.write_text('[ir]\nprofile = "gp2y0a21"\n')
    before = path.read_bytes()
    with pytest.raises(MailbotError):
        config.update(path, "ble", {"reception": "x"})
    assert path.read_bytes() == before


ROBOT_TOML = """# mailbot on robot-3 (the tunnel crew's notes stay)
[service]
robot_id = "robot-3"   # the fleet's name for it
home = "CTTC"

[ir]
profile = "gp2y0a21"
"""


def test_an_update_keeps_comments_order_mode_and_owner(tmp_path: Path) -> None:
    """``--write-config`` used to drop every comment and leave the file 0600, which locked out the
    service user."""
    path = tmp_path / "mailbot.toml"
    path.write_text(ROBOT_TOML)
    path.chmod(0o640)
    before = path.stat()
    config.update(path, "ble", {"rssi_at_1m_dbm": -61.0, "path_loss_exponent": 2.2})
    config.update(path, "ir", {"profile": "lineage"})
    text = path.read_text()
    assert text.startswith(ROBOT_TOML.replace('"gp2y0a21"', '"lineage"'))  # all of it, as written
    assert text.endswith("[ble]\nrssi_at_1m_dbm = -61.0\npath_loss_exponent = 2.2\n")
    after = path.stat()
    assert stat.S_IMODE(after.st_mode) == 0o640 and (after.st_uid, after.st_gid) == (
        before.st_uid,
        before.st_gid,
    )
    assert config.load(path).ir.profile == "lineage"


def test_a_new_config_file_is_readable_by_the_service_user(tmp_path: Path) -> None:
    path = tmp_path / "new" / "mailbot.toml"
    config.update(path, "wall_follow", {"c_e": 8.0})
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_an_update_through_a_symlink_rewrites_its_target(tmp_path: Path) -> None:
    target = tmp_path / "robot-3.toml"
    target.write_text(ROBOT_TOML)
    link = tmp_path / "mailbot.toml"
    link.symlink_to(target)
    config.update(link, "ble", {"path_loss_exponent": 2.0})
    assert link.is_symlink() and config.load(target).ble.path_loss_exponent == 2.0


def test_a_fit_the_checker_would_refuse_is_not_written(tmp_path: Path) -> None:
    """A rising RSSI fit gives a negative path-loss exponent: it used to be written, and then every
    simulated run refused the config."""
    path = tmp_path / "mailbot.toml"
    path.write_text(ROBOT_TOML)
    with pytest.raises(MailbotError) as caught:
        config.update(path, "ble", {"rssi_at_1m_dbm": -90.0, "path_loss_exponent": -1.66})
    assert caught.value.lines == [f"{path}: [ble] path_loss_exponent: must be at least 0, not -1.66"]
    assert path.read_text() == ROBOT_TOML


def test_ble_defaults_are_the_documented_fit() -> None:
    """BleConfig's numbers come from benchmarks.ble_fit; this catches one changing without the other."""
    if not (LINEAGE / "2021-22" / "beacon-testing").is_dir():
        pytest.skip("lineage beacon-testing files are not present")
    from benchmarks.ble_fit import analyse

    defaults = analyse(LINEAGE)["defaults"]
    expected = {k: v for k, v in dataclasses.asdict(BleConfig()).items() if k != "rssi_at_1m_by_beacon"}
    assert defaults == expected


def test_the_deployed_example_config_loads_and_says_what_it_sets() -> None:
    loaded = config.load(REPO / "deploy" / "mailbot.toml")
    assert loaded.service.serial_port == "/dev/create2"
    assert loaded.service.home == "UC"
    assert loaded.service.robot_id == "robot-1"
    assert loaded.ir.profile == "gp2y0a41"


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("[robot]\nwheel_base_m = 0\n", "[robot] wheel_base_m: must be a positive number, not 0.0"),
        ("[robot]\ncounts_per_rev = -508.8\n", "[robot] counts_per_rev: must be a positive number"),
        ("[robot]\nmax_wheel_mps = 2.0\n", "[robot] max_wheel_mps: the Create 2 drives its wheels at 0.5"),
        (
            '[ir]\nprofile = "sharp"\n',
            "[ir] profile: must be one of gp2y0a21, gp2y0a41, lineage, not 'sharp'",
        ),
        ("[clearance]\nbrake_mps2 = 0\n", "[clearance] brake_mps2: must be more than 0, not 0.0"),
        ("[clearance]\nreplan_after_s = -1\n", "[clearance] replan_after_s: must be a number, 0 or more"),
        ("[loop]\ntree_every = 0\n", "[loop] tree_every: must be 1 to 10 frames, not 0"),
        ("[loop]\ntree_every = 11\n", "[loop] tree_every: must be 1 to 10 frames, not 11"),
    ],
)
def test_values_the_physics_cannot_run_with_are_refused(tmp_path: Path, text: str, line: str) -> None:
    """These used to load, and divided by zero (or looked up a missing profile) mid-run."""
    path = tmp_path / "mailbot.toml"
    path.write_text(text)
    with pytest.raises(MailbotError) as caught:
        config.load(path)
    assert len(caught.value.lines) == 1 and caught.value.lines[0].startswith(f"{path}: {line}")


@pytest.mark.parametrize(
    ("text", "line"),
    [
        # Found by the fuzz suite (tests/fuzz/test_config_toml.py): these raised instead.
        ("a = " + "[" * 5000 + "]" * 5000 + "\n", "invalid TOML: nested too deeply"),  # RecursionError
        ("[ir]\nfront = 0\n", "[ir.front]: expected a table, not 0"),  # TypeError: IrMount()
        ("[service]\nbroker_port = 1\n", "[service] broker_port: moved to [broker] port"),
    ],
)
def test_hostile_configs_are_one_line(tmp_path: Path, text: str, line: str) -> None:
    path = tmp_path / "mailbot.toml"
    path.write_text(text)
    with pytest.raises(MailbotError) as caught:
        config.load(path)
    assert caught.value.lines == [f"{path}: {line}"]


def test_the_deployed_example_says_how_to_reach_the_broker() -> None:
    broker = config.load(REPO / "deploy" / "mailbot.toml").broker
    assert (broker.port, broker.password_file, broker.ca_file) == (
        8883,
        "/etc/mailbot/broker-password",
        "/etc/mailbot/broker-ca.crt",
    )


@pytest.mark.parametrize(
    ("robot_id", "rank"), [("mb-1", 0), ("mb-2", 1), ("mb-10", 9), ("robot-1", 0), ("canal", 0), ("mb-0", 0)]
)
def test_the_give_way_rank_is_the_ids_trailing_number_less_one(robot_id: str, rank: int) -> None:
    assert give_way_rank(robot_id) == rank
