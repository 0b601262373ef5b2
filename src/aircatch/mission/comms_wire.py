"""The network comms' datagram: framing, signature and envelope.

``MAGIC | len(sender) (1 byte) | sender | Ed25519 signature (64 bytes) | payload``; the signature
covers every byte but its own.  The sender's name is in the clear so that a receiver can drop a
datagram from an unlisted sender, from the wrong address or over its rate before it spends a
signature check on it.  The payload is canonical JSON (:class:`Envelope`): the message's type and
fields, the sender's epoch and sequence number, the wall-clock send time, the sender's mission
time, and the epoch of the receiver it is addressed to as the sender last heard it (the echo;
:mod:`aircatch.mission.comms_replay` says why).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from aircatch.mission.comms_keys import SIGNATURE_LEN, Identity
from aircatch.mission.comms_schema import (MAX_NAME_LEN, MISSION_TIME_LIMIT_S, SEQ_LIMIT, SchemaError,
                                           integer, name, number)

MAGIC = b"ACM2"
# Largest payload: a BallReport is some 400 bytes; a UDP datagram this size still crosses an
# Ethernet-MTU path in a few fragments.
MAX_PAYLOAD = 4096
MAX_DATAGRAM = len(MAGIC) + 1 + MAX_NAME_LEN + SIGNATURE_LEN + MAX_PAYLOAD
# Wall-clock send times (s since 1970): a few centuries, enough to tell a finite time from an
# overflow; the freshness check then holds it to the receiver's clock.
WALL_TIME_LIMIT_S = 1e10


@dataclass(frozen=True)
class Envelope:
    """What a datagram carries besides the signature.  ``epoch`` names the sender's run (a random
    number drawn at its start), ``seq`` counts up within it, ``ts`` is the wall-clock send time
    (s), ``t_send`` the sender's mission time at sending (s), ``echo`` the addressee's epoch as
    the sender last heard it (0: not heard yet)."""

    sender: str
    type: str
    body: dict
    epoch: int
    seq: int
    ts: float
    t_send: float
    echo: int


def _reject_constant(token: str) -> float:
    raise SchemaError(f"{token} is not a number the comms carry")


def pack(identity: Identity, env: Envelope) -> bytes:
    """The signed datagram of an envelope (sent as ``identity``); :class:`SchemaError` where a
    time is not finite or the payload too large."""
    number(env.ts, WALL_TIME_LIMIT_S, "ts")
    number(env.t_send, MISSION_TIME_LIMIT_S, "t")
    payload = json.dumps({"type": env.type, "body": env.body, "epoch": env.epoch, "seq": env.seq, "ts": env.ts,
                          "t": env.t_send, "echo": env.echo}, sort_keys=True, separators=(",", ":")).encode()
    if len(payload) > MAX_PAYLOAD:
        raise SchemaError(f"{env.type} too large for one datagram ({len(payload)} bytes)")
    return frame(identity, payload)


def frame(identity: Identity, payload: bytes) -> bytes:
    """Any payload framed and signed as ``identity`` (:func:`pack`'s last step; tests and tools
    sign arbitrary payloads with it)."""
    head = MAGIC + bytes([len(identity.name)]) + identity.name.encode("ascii")
    return head + identity.sign(head + payload) + payload


def split(data: bytes) -> tuple[str, bytes, bytes]:
    """(sender, signature, signed bytes) of a datagram, before any check of the signature;
    :class:`SchemaError` when it is not framed as one."""
    n0 = len(MAGIC)
    if len(data) < n0 + 1 or not data.startswith(MAGIC):
        raise SchemaError("no comms magic")
    n = data[n0]
    head_end = n0 + 1 + n
    if not 0 < n <= MAX_NAME_LEN or len(data) < head_end + SIGNATURE_LEN:
        raise SchemaError("truncated datagram")
    try:
        sender = name(data[n0 + 1:head_end].decode("ascii"), "sender")
    except UnicodeDecodeError:
        raise SchemaError("sender: not ASCII") from None
    sig = data[head_end:head_end + SIGNATURE_LEN]
    return sender, sig, data[:head_end] + data[head_end + SIGNATURE_LEN:]


def parse(sender: str, signed: bytes) -> Envelope:
    """The envelope of a datagram whose signature checked; :class:`SchemaError` naming what does
    not fit.  The body's fields are left to :func:`aircatch.mission.comms_schema.decode_message`."""
    payload = signed[len(MAGIC) + 1 + len(sender):]
    try:
        d = json.loads(payload, parse_constant=_reject_constant)
    except (ValueError, RecursionError) as e:
        # json's scanner raises RecursionError on deep nesting (a 3,000-deep array), cleanly.
        raise SchemaError(f"payload is not JSON: {type(e).__name__}") from None
    if not isinstance(d, dict) or set(d) != {"type", "body", "epoch", "seq", "ts", "t", "echo"}:
        raise SchemaError("envelope: wrong fields")
    if not isinstance(d["type"], str) or not isinstance(d["body"], dict):
        raise SchemaError("envelope: type or body of the wrong kind")
    return Envelope(sender, d["type"], d["body"], integer(d["epoch"], 1, SEQ_LIMIT, "epoch"),
                    integer(d["seq"], 1, SEQ_LIMIT, "seq"), number(d["ts"], WALL_TIME_LIMIT_S, "ts"),
                    number(d["t"], MISSION_TIME_LIMIT_S, "t"), integer(d["echo"], 0, SEQ_LIMIT, "echo"))
