"""Who may speak on the network comms, and as what: each UAV and each operator has its own Ed25519
signing key and a role; a receiver lists the senders it hears (name, role, public key, and
optionally the address they send from) and takes from each only the messages its role may send.

Why signatures (Ed25519, from the ``cryptography`` package's OpenSSL binding) and not an HMAC key
per sender: whoever checks an HMAC holds the key that makes it, so every UAV able to check the
operator's abort could forge one, and one captured UAV could speak as all the others.  With
signatures a receiver holds public keys only: the operator's private key lives on the operator's
computer alone, each UAV's on that UAV.  Signing costs some 0.1 ms and checking some 0.3 ms on a
loaded computer, at the tens of messages a second the UAVs exchange.

Keys are written as the base64 of the raw 32 bytes (``aircatch keygen``) or as PEM (``openssl
genpkey -algorithm ed25519``; ``openssl pkey -pubout`` for the public half).
"""

from __future__ import annotations

import base64
import binascii
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from aircatch.errors import CommsError
from aircatch.messages import (AbortAck, BallReport, GrabReport, Hello, OperatorAbort, PeerState,
                               PeerStatus)
from aircatch.mission.comms_schema import name as schema_name

SIGNATURE_LEN = 64
_RAW_KEY_LEN = 32
# A private key's 32 bytes, drawn at random, hold some 30 distinct values (fewer than 16 with a
# probability below 1e-20); a key with fewer was typed or derived from a pattern (16 spaces,
# "aaaa...", a counter) and is refused.
MIN_DISTINCT_KEY_BYTES = 16

_UAV = frozenset({PeerState, PeerStatus, AbortAck, Hello})
# The messages each role may send: what its agent and runner send, nothing more.  Only an
# operator aborts; an operator sends nothing else.
ROLE_MESSAGES: dict[str, frozenset[type]] = {
    "grabber": _UAV | {GrabReport},
    "tracker": _UAV | {BallReport},
    "operator": frozenset({OperatorAbort, Hello}),
}
UAV_ROLES = frozenset({"grabber", "tracker"})


def _at(where: str | None, text: str) -> str:
    return text if where is None else f"{where}: {text}"


def _raw(text: str | bytes, pem_load, where: str | None):
    """The raw 32 bytes of a base64 key, or the key object of a PEM one."""
    data = (text.encode() if isinstance(text, str) else bytes(text)).strip()
    if data.startswith(b"-----BEGIN"):
        try:
            return pem_load(data)
        except (ValueError, TypeError) as e:
            raise CommsError(_at(where, f"not a PEM Ed25519 key ({e})")) from None
    try:
        raw = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError):
        raw = b""
    if len(raw) != _RAW_KEY_LEN:
        raise CommsError(_at(where, "not an Ed25519 key: give the base64 of its 32 bytes (`aircatch keygen`) "
                                    "or a PEM file (`openssl genpkey -algorithm ed25519`)"))
    return raw


def load_private_key(text: str | bytes, where: str | None = None) -> Ed25519PrivateKey:
    """An Ed25519 private key from base64 or PEM text; :class:`CommsError` (naming ``where``)
    when it is none, or a weak one."""
    k = _raw(text, lambda d: serialization.load_pem_private_key(d, password=None), where)
    if isinstance(k, bytes):
        k = Ed25519PrivateKey.from_private_bytes(k)
    if not isinstance(k, Ed25519PrivateKey):
        raise CommsError(_at(where, f"a {type(k).__name__}, not an Ed25519 private key"))
    seed = k.private_bytes(serialization.Encoding.Raw, serialization.PrivateFormat.Raw,
                           serialization.NoEncryption())
    if len(set(seed)) < MIN_DISTINCT_KEY_BYTES:
        raise CommsError(_at(where, f"a weak key ({len(set(seed))} distinct byte values of 32): make one "
                                    "with `aircatch keygen`"))
    return k


def load_public_key(text: str | bytes, where: str | None = None) -> Ed25519PublicKey:
    """An Ed25519 public key from base64 or PEM text."""
    k = _raw(text, serialization.load_pem_public_key, where)
    if isinstance(k, bytes):
        k = Ed25519PublicKey.from_public_bytes(k)
    if not isinstance(k, Ed25519PublicKey):
        raise CommsError(_at(where, f"a {type(k).__name__}, not an Ed25519 public key"))
    return k


def public_text(key: Ed25519PrivateKey | Ed25519PublicKey) -> str:
    """The base64 of a key's public half, as the others' ``comms.senders`` list it."""
    pub = key.public_key() if isinstance(key, Ed25519PrivateKey) else key
    return base64.b64encode(pub.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)).decode()


def private_text(key: Ed25519PrivateKey) -> str:
    return base64.b64encode(key.private_bytes(serialization.Encoding.Raw, serialization.PrivateFormat.Raw,
                                              serialization.NoEncryption())).decode()


def write_key_pair(directory: str | Path, name: str) -> tuple[Path, str]:
    """A new key pair: the private key written to ``DIR/NAME.key`` (readable by its owner only,
    never overwritten), the public key in ``DIR/NAME.pub``; returns (private path, public text)."""
    d = Path(directory)
    priv, pub = d / f"{name}.key", d / f"{name}.pub"
    key = Ed25519PrivateKey.generate()
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd = os.open(priv, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(private_text(key) + "\n")
        pub.write_text(public_text(key) + "\n")
    except FileExistsError:
        raise CommsError(f"{priv} exists: not overwriting a key") from None
    except OSError as e:
        raise CommsError(f"cannot write the key pair in {d}: {e}") from None
    return priv, public_text(key)


@dataclass(frozen=True)
class Identity:
    """This computer on the comms: its name and its private key."""

    name: str
    key: Ed25519PrivateKey

    def __post_init__(self) -> None:
        schema_name(self.name, "comms name")

    def sign(self, data: bytes) -> bytes:
        return self.key.sign(data)


@dataclass(frozen=True)
class Sender:
    """A sender a receiver listens to: its role, public key, and the host (and port) its
    datagrams must come from (None: any)."""

    name: str
    role: str
    key: Ed25519PublicKey
    host: str | None = None
    port: int | None = None

    def may_send(self, msg_type: type) -> bool:
        return msg_type in ROLE_MESSAGES[self.role]

    def sends_from(self, address: tuple[str, int]) -> bool:
        return (self.host is None or address[0] == self.host) and (self.port is None or address[1] == self.port)

    def verify(self, signature: bytes, data: bytes) -> bool:
        try:
            self.key.verify(signature, data)
        except InvalidSignature:
            return False
        return True


class Keyring:
    """The senders a receiver listens to, by name."""

    def __init__(self, senders: list[Sender]) -> None:
        for s in senders:
            if s.role not in ROLE_MESSAGES:
                raise CommsError(f"sender {s.name}: unknown role {s.role!r} ({', '.join(ROLE_MESSAGES)})")
        self.senders = {s.name: s for s in senders}

    def get(self, name: str) -> Sender | None:
        return self.senders.get(name)

    def uavs(self) -> list[str]:
        """The listed UAVs' names."""
        return sorted(n for n, s in self.senders.items() if s.role in UAV_ROLES)
