"""A real Mosquitto run with the shipped deploy/mosquitto/ config: TLS with a CA made here by
openssl, the shipped ACL file, a password file made by mosquitto_passwd. Only the paths and the
port are rewritten, so the tests check the file a robot's broker really runs."""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from tests.service.broker import Mosquitto

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy" / "mosquitto"
#: Accounts made for the tests: the ACL file's robots, operator and dispatcher.
PASSWORDS = {
    "robot-1": "r1-secret",
    "robot-2": "r2-secret",
    "operator": "op-secret",
    "dispatcher": "d-secret",
}


@dataclass(frozen=True)
class Pki:
    """A CA, the broker's certificate (for 127.0.0.1 and localhost) and a client certificate."""

    ca: Path
    broker_cert: Path
    broker_key: Path
    client_cert: Path
    client_key: Path
    other_ca: Path  # a CA that signed nothing here: a broker "verified" by it is an impostor


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_pki(directory: Path) -> Pki:
    """Keys and certificates under ``directory`` (EC P-256: quick to make)."""
    directory.mkdir(parents=True, exist_ok=True)
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    for ca in ("ca", "other-ca"):
        _openssl("req", "-x509", *ec, "-keyout", f"{ca}.key", "-out", f"{ca}.crt", "-days", "30",
                 "-subj", f"/CN=mailbot test {ca}", cwd=directory)  # fmt: skip
    (directory / "broker.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    for name, subject, ext in (
        ("broker", "/CN=localhost", ["-extfile", "broker.ext"]),
        ("client", "/CN=robot-1", []),
    ):
        _openssl("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", subject, cwd=directory)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.crt", "-CAkey", "ca.key", "-CAcreateserial",
                 "-out", f"{name}.crt", "-days", "30", *ext, cwd=directory)  # fmt: skip
    for key in directory.glob("*.key"):
        key.chmod(0o600)
    return Pki(
        directory / "ca.crt",
        directory / "broker.crt",
        directory / "broker.key",
        directory / "client.crt",
        directory / "client.key",
        directory / "other-ca.crt",
    )


def tools_missing() -> str | None:
    """Why these tests cannot run here, or None."""
    for tool in ("openssl", "mosquitto_passwd"):
        if shutil.which(tool) is None:
            return f"{tool} not installed"
    return None


def secure_broker(directory: Path, binary: str, pki: Pki, *, require_certificate: bool = False) -> Mosquitto:
    """A Mosquitto on a free port running deploy/mosquitto/mailbot.conf with the shipped ACL file."""
    directory.mkdir(parents=True, exist_ok=True)
    passwd = directory / "mailbot.passwd"
    for i, (user, password) in enumerate(PASSWORDS.items()):
        create = ["-c"] if i == 0 else []
        subprocess.run(
            ["mosquitto_passwd", *create, "-b", str(passwd), user, password], check=True, timeout=30
        )
    acl = directory / "mailbot.acl"
    shutil.copyfile(DEPLOY / "mailbot.acl", acl)
    server = Mosquitto(directory, binary)
    paths = {
        "cafile": str(pki.ca),
        "certfile": str(pki.broker_cert),
        "keyfile": str(pki.broker_key),
        "password_file": str(passwd),
        "acl_file": str(acl),
    }
    # What Debian's /etc/mosquitto/mosquitto.conf sets before it includes conf.d/mailbot.conf.
    lines = ["persistence true", f"persistence_location {directory / 'data'}/"]
    for shipped in (DEPLOY / "mailbot.conf").read_text().splitlines():
        key = shipped.split(" ", 1)[0]
        if key == "listener":
            lines.append(f"listener {server.port} 127.0.0.1")
        elif key in paths:
            lines.append(f"{key} {paths.pop(key)}")
        elif shipped.strip() == "# require_certificate true" and require_certificate:
            lines.append("require_certificate true")
        else:
            lines.append(shipped)
    assert not paths, f"deploy/mosquitto/mailbot.conf no longer sets {sorted(paths)}"
    server.write_config("\n".join(lines) + "\n")
    return server
