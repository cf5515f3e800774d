"""``mailbot jobs``: add, list, show, cancel and resume on a real job file, as an operator types them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mailbot import config
from mailbot.cli import main
from mailbot.service.jobs import JobState, JobStore
from mailbot.service.memory import remember_estop


@pytest.fixture(autouse=True)
def no_user_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(config.CONFIG_ENV, str(tmp_path / "absent.toml"))


def jobs_cli(capsys: pytest.CaptureFixture[str], db: Path, *argv: str) -> tuple[int, str, str]:
    try:
        code = main(["jobs", *argv[:1], "--jobs", str(db), *argv[1:]])
    except SystemExit as exc:  # argparse's usage errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def test_cancel_and_resume_a_paused_job(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "jobs.sqlite"
    assert jobs_cli(capsys, db, "add", "--to", "Robertson")[0] == 0
    assert jobs_cli(capsys, db, "add", "--to", "Canal")[0] == 0
    with JobStore.open(db) as store:  # as a service killed mid-delivery leaves it, once restarted
        store.transition(1, JobState.RUNNING)
        store.transition(1, JobState.PAUSED, reason="service restarted mid-delivery (leg 0)")
    code, out, _ = jobs_cli(capsys, db, "resume", "1", "--json")
    assert code == 0 and json.loads(out)["state"] == "running"
    code, out, _ = jobs_cli(capsys, db, "cancel", "1")
    assert (code, out) == (0, "job 1: here → Robertson, cancelled\n")
    code, _, err = jobs_cli(capsys, db, "resume", "1")
    assert code == 1 and err == "job 1 is cancelled; it cannot become running\n"
    code, out, _ = jobs_cli(capsys, db, "show", "1", "--json")
    states = [state for _, state, _ in json.loads(out)["history"]]
    assert states == ["queued", "running", "paused", "running", "cancelled"]
    code, out, _ = jobs_cli(capsys, db, "cancel", "2")
    assert code == 0 and "cancelled" in out


def test_resume_is_refused_while_the_estop_is_engaged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "jobs.sqlite"
    jobs_cli(capsys, db, "add", "--to", "Robertson")
    with JobStore.open(db) as store:
        store.transition(1, JobState.RUNNING)
        store.transition(1, JobState.PAUSED)
        remember_estop(store, True)
    code, _, err = jobs_cli(capsys, db, "resume", "1")
    assert code == 1 and err == "the e-stop is engaged: release it before resuming a job\n"
    with JobStore.open(db) as store:
        assert store.get(1).state is JobState.PAUSED


@pytest.mark.parametrize("number", ["99999999999999999999999", "0", "-3", "x"])
@pytest.mark.parametrize("verb", ["show", "cancel", "resume"])
def test_a_job_number_out_of_range_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], verb: str, number: str
) -> None:
    """``jobs show 99999999999999999999999`` used to fail with SQLite's OverflowError."""
    code, out, err = jobs_cli(capsys, tmp_path / "jobs.sqlite", verb, number)
    assert code == 2 and out == ""
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("mailbot jobs ")


def test_a_job_number_within_range_but_unknown_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "jobs.sqlite"
    code, _, err = jobs_cli(capsys, db, "show", str(2**63 - 1))
    assert code == 1 and err == f"job {2**63 - 1}: no such job in {db}\n"
    code, _, err = jobs_cli(capsys, db, "cancel", "7")
    assert code == 1 and err == "job 7: no such job\n"
