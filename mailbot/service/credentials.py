"""Where the broker is and who a client is there: the ``[broker]`` config made ready to connect.

The password is read from its own file (never from the world-readable config) and TLS material is
loaded into an ``ssl.SSLContext`` here, when the link is built, so a missing file, a password file
anyone may read or a key that does not match its certificate stops ``mailbot run`` with one line
naming the file, not a paho exception later in its network thread (docs/mqtt.md, "Security").
"""

from __future__ import annotations

import os
import ssl
import stat
from dataclasses import dataclass
from pathlib import Path

from mailbot.config import BrokerConfig
from mailbot.errors import MailbotError

#: MQTT 5 carries a password of at most 65535 bytes.
MAX_PASSWORD_BYTES = 65535


@dataclass(frozen=True)
class BrokerAccess:
    """One broker endpoint and the identity to present there."""

    host: str
    port: int
    #: None: connect without credentials.
    username: str | None = None
    password: str | None = None
    #: None: plain TCP.
    tls: ssl.SSLContext | None = None

    @property
    def address(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"

    def describe(self) -> str:
        """For the log: where, as whom, and whether encrypted (never the password)."""
        who = f" as {self.username}" if self.username else " (anonymous)"
        return f"{self.address}{who}, {'TLS' if self.tls else 'no TLS'}"


def broker_access(
    broker: BrokerConfig, default_username: str, host: str | None = None, port: int | None = None
) -> BrokerAccess:
    """``broker`` ready to connect as ``broker.username or default_username``; ``host``/``port``
    override the config's (``--broker``). Raises ``MailbotError`` naming the file at fault."""
    username = password = None
    if broker.password_file:
        username = broker.username or default_username
        password = read_password(Path(broker.password_file))
    tls = None
    if broker.ca_file:
        tls = tls_context(Path(broker.ca_file), _path(broker.cert_file), _path(broker.key_file))
    return BrokerAccess(
        host if host is not None else broker.host,
        port if port is not None else broker.port,
        username,
        password,
        tls,
    )


def read_password(path: Path) -> str:
    """The first line of ``path``. The file must be a regular file that others cannot read, as
    ssh insists for a key: a password in a world-readable file is a password anyone has."""
    where = f"[broker] password_file {path}"
    try:
        fd = os.open(path, os.O_RDONLY)  # a symlink (to /run/secrets, say) is followed
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise MailbotError(f"{where}: not a regular file")
            if info.st_mode & stat.S_IROTH:
                raise MailbotError(
                    f"{where}: readable by everyone (mode {stat.filemode(info.st_mode)}); chmod 600 or 640 it"
                )
            data = os.read(fd, MAX_PASSWORD_BYTES + 2)
        finally:
            os.close(fd)
    except FileNotFoundError:
        raise MailbotError(f"{where}: no such file") from None
    except PermissionError:
        raise MailbotError(f"{where}: permission denied (the service user must be able to read it)") from None
    except IsADirectoryError:
        raise MailbotError(f"{where}: not a regular file") from None
    except OSError as err:
        raise MailbotError(f"{where}: {err.strerror or err}") from None
    line = data.split(b"\n", 1)[0].removesuffix(b"\r")
    if len(line) > MAX_PASSWORD_BYTES:
        raise MailbotError(f"{where}: the password is longer than MQTT's {MAX_PASSWORD_BYTES} bytes")
    try:
        password = line.decode("utf-8")
    except UnicodeDecodeError:
        raise MailbotError(f"{where}: the password is not UTF-8 text") from None
    if not password:
        raise MailbotError(f"{where}: the first line is empty (the file should hold the password)")
    return password


def tls_context(ca_file: Path, cert_file: Path | None, key_file: Path | None) -> ssl.SSLContext:
    """A client context that verifies the broker against ``ca_file`` (and its host name), with
    ``cert_file``/``key_file`` as the client's certificate where given."""
    try:
        context = ssl.create_default_context(cafile=str(ca_file))
    except FileNotFoundError:
        raise MailbotError(f"[broker] ca_file {ca_file}: no such file") from None
    except (ssl.SSLError, OSError, ValueError) as err:
        raise MailbotError(f"[broker] ca_file {ca_file}: not a PEM CA certificate ({_reason(err)})") from None
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    if cert_file is not None and key_file is not None:
        for name, path in (("cert_file", cert_file), ("key_file", key_file)):
            if not path.is_file():
                raise MailbotError(f"[broker] {name} {path}: no such file")
        try:
            context.load_cert_chain(str(cert_file), str(key_file))
        except (ssl.SSLError, OSError, ValueError) as err:
            pair = f"[broker] cert_file {cert_file}, key_file {key_file}"
            raise MailbotError(f"{pair}: not a certificate and its key ({_reason(err)})") from None
    return context


def _path(text: str) -> Path | None:
    return Path(text) if text else None


def _reason(err: BaseException) -> str:
    if isinstance(err, ssl.SSLError) and err.reason:
        return str(err.reason).lower().replace("_", " ")
    return getattr(err, "strerror", None) or str(err)
