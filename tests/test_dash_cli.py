"""``mailbot dash`` from the command line: every bad argument or file is one line and a non-zero
exit before the screen is taken over (the dashboard itself is tested in tests/tui/)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mailbot import config
from mailbot.cli import main


@pytest.fixture(autouse=True)
def no_user_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        code = main(["dash", *argv])
    except SystemExit as exc:  # argparse's usage errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    """A user error is one line on stderr; a usage error is argparse's usage, then one error line."""
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    errors = [line for line in lines if "error:" in line]
    assert len(lines) == 1 or len(errors) == 1, err
    return lines[0] if len(lines) == 1 else errors[0]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--speed", "5"], "--speed needs --sim or --replay"),
        (["--seed", "3"], "--at and --seed need --sim"),
        (["--sim", "--map", "atlantis"], "atlantis"),
        (["--sim"], "needs a terminal"),  # pytest's stdin is not one
        (["--sim", "--at", "Nowhere"], "Nowhere"),
    ],
)
def test_user_errors_are_one_line_and_exit_1(
    capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 1 and out == ""
    assert message in one_error_line(err)


@pytest.mark.parametrize(
    "argv",
    [
        ["--sim", "--broker", "localhost"],
        ["--sim", "--replay", "x.jsonl"],
        ["--sim", "--speed", "0"],
        ["--sim", "--speed", "51"],
        ["--sim", "--speed", "fast"],
        ["--sim", "--seed", "-1"],
    ],
)
def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert "error:" in one_error_line(err)


def test_a_bad_record_names_its_file_and_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    record = tmp_path / "run.jsonl"
    record.write_text(
        '{"t": 0, "tree": [[0, "behaviour", "Idle"]], "tree_status": "R", "blackboard": {}}\n'
        '{"t": 1, "tree_status": "R", "blackboard": {}}\nnot json\n'
    )
    code, _, err = run(capsys, "--replay", str(record))
    assert code == 1
    assert f"{record}:3: not a JSON object" in one_error_line(err)
    code, _, err = run(capsys, "--replay", str(tmp_path / "missing.jsonl"))
    assert code == 1
    assert "missing.jsonl: cannot read the record" in one_error_line(err)


def test_a_good_record_gets_as_far_as_the_terminal(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    record = tmp_path / "run.jsonl"
    record.write_text('{"t": 0, "tree": [[0, "behaviour", "Idle"]], "tree_status": "R", "blackboard": {}}\n')
    code, _, err = run(capsys, "--replay", str(record))
    assert code == 1 and "needs a terminal" in one_error_line(err)


def test_a_broker_password_file_others_can_read_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    secret = tmp_path / "password"
    secret.write_text("hunter2\n")
    secret.chmod(0o644)
    cfg = tmp_path / "mailbot.toml"
    cfg.write_text(f'[broker]\npassword_file = "{secret}"\n')
    code, _, err = run(capsys, "--config", str(cfg))
    assert code == 1
    assert "readable by everyone" in one_error_line(err)
