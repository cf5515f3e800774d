"""The robot's config (TOML): any text is a checked Config or lines naming the file and the
section and key; an update writes only what loads back. Never another exception."""

from __future__ import annotations

import dataclasses
import math
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mailbot import config
from mailbot.config import Config
from mailbot.errors import MailbotError
from tests.fuzz.conftest import FUZZ, fewer
from tests.fuzz.strategies import NEWLINES, ODD, encoded, token_text

SOURCE = "/etc/mailbot/mailbot.toml"
#: Every section and key the config knows, from the dataclasses themselves.
SECTIONS = {
    f.name: [k.name for k in dataclasses.fields(getattr(Config(), f.name))]
    for f in dataclasses.fields(Config)
}
#: TOML values of every kind, in range and out: the checker must take or refuse each.
VALUES = (
    "0", "1", "-1", "0.5", "0.235", "2.0", "1e400", "-1e400", "nan", "-nan", "inf", "-inf", "+inf", "1e-320",
    "9223372036854775807", "-9223372036854775808", "99999999999999999999", "0x10", "0o7", "0b1", "1_000",
    "true", "false", '"robot-1"', '""', '"carleton"', '"gp2y0a41"', '"UC"', '"/dev/null"', '" "', "'a/b'",
    '"\\u001b[2J"', "[]", "[1, 2]", '["a", 1]', "{}", "{x = 1}", "1979-05-27", "07:32:00", '"""x"""',
)  # fmt: skip
TOKENS = (
    *(f"[{name}]\n" for name in SECTIONS),
    *(f"{key} = " for keys in SECTIONS.values() for key in keys),
    *VALUES, *NEWLINES, *ODD, "[", "]", "=", ".", "[[service]]\n", "[ir.profile]\n", "unknown = ", "# c\n",
)  # fmt: skip


def refused_in_lines(error: MailbotError) -> None:
    for line in str(error).splitlines():
        assert line.startswith(f"{SOURCE}: "), line


def well_formed(cfg: Config) -> None:
    """What the physics divides by and what the service connects with is sane in any Config."""
    robot = cfg.robot
    for value in (robot.wheel_base_m, robot.wheel_diameter_m, robot.counts_per_rev, robot.max_wheel_mps):
        assert math.isfinite(value) and value > 0
    assert 0 < cfg.service.max_speed_mps <= 0.5
    assert 0 < cfg.broker.port < 65536
    for section in dataclasses.fields(cfg):
        for key in dataclasses.fields(getattr(cfg, section.name)):
            value = getattr(getattr(cfg, section.name), key.name)
            if isinstance(value, float):
                assert not math.isnan(value), f"[{section.name}] {key.name} is NaN"


def parse_bytes(data: bytes) -> Config:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise MailbotError(f"{SOURCE}: not UTF-8 text") from None
    return config.parse(text, SOURCE)


@FUZZ
@given(st.binary(max_size=200) | encoded(token_text(TOKENS, 80)))
def test_any_text_is_a_config_or_lines_naming_the_file(data: bytes) -> None:
    try:
        cfg = parse_bytes(data)
    except MailbotError as error:
        refused_in_lines(error)
        return
    well_formed(cfg)


SECTION_VALUES = st.sampled_from(list(SECTIONS)).flatmap(
    lambda section: st.tuples(
        st.just(section),
        st.dictionaries(
            st.sampled_from([*SECTIONS[section], "unknown"]),
            st.sampled_from(VALUES).map(
                lambda v: tomllib.loads(f"v = {v}")["v"] if v != "-nan" else math.nan
            ),
            max_size=3,
        ),
    )
)


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(dir="/dev/shm" if Path("/dev/shm").is_dir() else None) as directory:
        yield Path(directory) / "mailbot.toml"


@fewer(10)  # tomlkit writes a file each time: 20 ms
@given(st.sampled_from(["", "# the robot\n[service]\nrobot_id = 'r2'  # keep\n", "[ble]\n"]), SECTION_VALUES)
def test_an_update_writes_only_what_loads_back(
    scratch: Path, before: str, change: tuple[str, dict[str, object]]
) -> None:
    section, values = change
    scratch.write_text(before)
    try:
        updated = config.update(scratch, section, values)
    except MailbotError as error:
        for line in str(error).splitlines():
            assert line.startswith(f"{scratch}: "), line
        assert scratch.read_text() == before  # nothing half-written
        return
    loaded = config.load(scratch)
    assert loaded == updated
    for key, value in values.items():
        got = getattr(getattr(loaded, section), key)
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(got)
        else:
            assert got == value or (isinstance(got, float) and got == float(value))  # type: ignore[arg-type]
    if "# keep" in before:
        assert "# keep" in scratch.read_text()
