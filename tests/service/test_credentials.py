"""Reading the broker's credentials and TLS files: each mistake is one line naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from mailbot.config import BrokerConfig
from mailbot.errors import MailbotError
from mailbot.service.credentials import MAX_PASSWORD_BYTES, broker_access, read_password, tls_context


def secret(tmp_path: Path, data: bytes, mode: int = 0o600) -> Path:
    path = tmp_path / "password"
    path.write_bytes(data)
    path.chmod(mode)
    return path


@pytest.mark.parametrize(
    ("data", "password"),
    [
        (b"s3cret\n", "s3cret"),
        (b"s3cret", "s3cret"),
        (b"s3cret\r\nignored\n", "s3cret"),
        ("pässwörd\n".encode(), "pässwörd"),
    ],
)
def test_the_password_is_the_first_line(tmp_path: Path, data: bytes, password: str) -> None:
    assert read_password(secret(tmp_path, data)) == password


@pytest.mark.parametrize(
    ("data", "mode", "message"),
    [
        (b"s3cret\n", 0o644, "readable by everyone (mode -rw-r--r--); chmod 600 or 640 it"),
        (b"", 0o600, "the first line is empty (the file should hold the password)"),
        (b"\nsecret\n", 0o640, "the first line is empty (the file should hold the password)"),
        (b"\xff\xfe\n", 0o600, "the password is not UTF-8 text"),
        (b"x" * (MAX_PASSWORD_BYTES + 1), 0o600, "the password is longer than MQTT's 65535 bytes"),
    ],
    ids=["world-readable", "empty", "blank-first-line", "not-utf8", "too-long"],
)
def test_a_bad_password_file_is_one_line_naming_it(
    tmp_path: Path, data: bytes, mode: int, message: str
) -> None:
    path = secret(tmp_path, data, mode)
    with pytest.raises(MailbotError) as raised:
        read_password(path)
    assert str(raised.value) == f"[broker] password_file {path}: {message}"


def test_a_missing_or_odd_password_file(tmp_path: Path) -> None:
    with pytest.raises(MailbotError, match="no such file"):
        read_password(tmp_path / "nowhere")
    with pytest.raises(MailbotError, match="not a regular file"):
        read_password(tmp_path)


def test_a_symlink_to_a_private_file_is_followed(tmp_path: Path) -> None:
    link = tmp_path / "link"
    link.symlink_to(secret(tmp_path, b"via-link\n"))
    assert read_password(link) == "via-link"


def test_access_uses_the_robot_id_unless_a_username_is_given(tmp_path: Path) -> None:
    path = secret(tmp_path, b"pw\n")
    assert broker_access(BrokerConfig(), "robot-1").username is None
    robot = broker_access(BrokerConfig(password_file=str(path)), "robot-1")
    assert (robot.username, robot.password, robot.tls) == ("robot-1", "pw", None)
    named = broker_access(BrokerConfig(username="alice", password_file=str(path)), "robot-1", "::1", 8883)
    assert (named.username, named.address) == ("alice", "[::1]:8883")
    assert named.describe() == "[::1]:8883 as alice, no TLS"


def test_bad_tls_files_are_one_line_naming_them(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pem"
    junk.write_text("not a certificate\n")
    with pytest.raises(MailbotError, match=rf"^\[broker\] ca_file {tmp_path}/none.pem: no such file$"):
        tls_context(tmp_path / "none.pem", None, None)
    with pytest.raises(MailbotError, match=rf"^\[broker\] ca_file {junk}: not a PEM CA certificate"):
        tls_context(junk, None, None)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"port": 0}, "port: must be 1–65535"),
        ({"host": ""}, "host: must be a host name"),
        ({"username": "robot-1"}, "username: needs password_file"),
        ({"cert_file": "c.pem", "key_file": "k.pem"}, "cert_file: needs ca_file"),
        ({"ca_file": "ca.pem", "cert_file": "c.pem"}, "give both or neither"),
    ],
)
def test_the_broker_section_is_checked(values: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        BrokerConfig(**values)  # type: ignore[arg-type]
