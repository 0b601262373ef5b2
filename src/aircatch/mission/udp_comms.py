"""Comms between our UAVs over the network: the in-simulation bus's interface
(``register``/``send``/``receive``, :class:`aircatch.mission.comms.MessageBus`) over UDP, so the
agents run unchanged.

Every datagram is signed by its sender's own Ed25519 key (:mod:`aircatch.mission.comms_keys`,
which says why signatures) and framed as :mod:`aircatch.mission.comms_wire` describes.  A
receiver takes a datagram only from a sender it lists, from that sender's address where one is
given, within that sender's rate, with a signature that checks, with every field fitting the
schema (:mod:`aircatch.mission.comms_schema`), of a type that sender's role may send, fresh, not
replayed and addressed to this run of the receiver (:mod:`aircatch.mission.comms_replay`).
Anything else is counted (:class:`UdpLinkStats`) and dropped, never raised into the mission.
The receive loop is bounded per poll and the real peers have queues of their own
(:mod:`aircatch.mission.comms_sockets`).

On delivery a message's times and sequence numbers are rewritten into the receiver's terms:

* ``t`` (its sender's mission clock) becomes ``now - age``, the age being (sender's mission time
  at sending - t) plus the transit time by the wall clocks; the UAVs' clocks must agree to well
  within ``max_age_s`` (GPS time or chrony on hardware; the same machine in tests);
* ``seq`` becomes the count of that sender's messages of that type delivered here.  The bus has
  already refused replays and reordering, and a restarted sender, whose own count starts again
  at 1, is then not taken for a replayer by the consumers that compare sequence numbers
  (``BallPerception.ingest_report``).

An operator's abort is answered: the onboard runner calls :meth:`UdpBus.acknowledge` once it has
acted on it, and :func:`send_abort` repeats the abort until each listed UAV has acknowledged it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

from aircatch.errors import CommsError
from aircatch.messages import AbortAck, Hello, OperatorAbort, PeerStatus
from aircatch.mission.comms_keys import UAV_ROLES, Identity, Keyring, Sender
from aircatch.mission.comms_replay import HELLO_INTERVAL_S, ReplayGuard, SendSequence, Verdict
from aircatch.mission.comms_schema import MESSAGE_TYPES, SchemaError, decode_message, encode_message
from aircatch.mission.comms_sockets import CommsSockets, TokenBucket
from aircatch.mission.comms_wire import Envelope, pack, parse, split

__all__ = ["AbortAck", "CommsError", "OperatorAbort", "PeerStatus", "UdpBus", "UdpLinkStats", "parse_address",
           "send_abort"]

log = logging.getLogger("aircatch.comms")

# Signature checks per poll on datagrams from the open socket (an operator's, or a flood naming a
# listed sender from elsewhere): an operator sends a few a second, and each check costs some
# 0.3 ms, so a flood of well-framed datagrams costs at most a few milliseconds a poll.
OPEN_VERIFY_BUDGET = 8
# A listed sender's datagrams per second accepted before the signature check, as a multiple of
# max_rate_hz (the sender's own limit on its messages: twice it for jitter bunching them up), plus
# its Hellos; as many at once.
RX_RATE_FACTOR = 2.0
# (sender, address) pairs whose rate and Hellos are tracked: the oldest are forgotten beyond
# this, so a flood from ever new source ports costs bounded memory.
TRACKED_ADDRESSES = 256
# `aircatch abort`: the abort is repeated this often (s) until every listed UAV acknowledged it
# (UDP may drop one; the first also starts the handshake), for at most ABORT_TIMEOUT_S: a UAV
# answers within a round trip and a loop iteration of its runner (some 0.1 s).
ABORT_RESEND_S = 0.2
ABORT_TIMEOUT_S = 3.0
_ABORT_POLL_S = 0.01


@dataclass
class UdpLinkStats:
    sent: int = 0
    send_errors: int = 0
    send_invalid: int = 0
    dropped_rate: int = 0
    dropped_flood: int = 0
    delivered: int = 0
    rejected_unknown: int = 0
    rejected_forged: int = 0
    rejected_role: int = 0
    rejected_replayed: int = 0
    rejected_stale: int = 0
    rejected_unsynced: int = 0
    rejected_malformed: int = 0

    @property
    def rejected(self) -> int:
        return (self.rejected_unknown + self.rejected_forged + self.rejected_role + self.rejected_replayed
                + self.rejected_stale + self.rejected_unsynced + self.rejected_malformed)


def parse_address(s: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (HOST, PORT)."""
    host, sep, port = s.rpartition(":")
    if not sep or not host:
        raise CommsError(f"an address is HOST:PORT, got {s!r}")
    try:
        p = int(port)
    except ValueError:
        raise CommsError(f"bad port in {s!r}") from None
    if not 0 <= p <= 65535:
        raise CommsError(f"port out of range in {s!r}")
    return host, p


class UdpBus:
    """Broadcast to ``peers`` over UDP, signed as ``identity``, hearing the senders of
    ``keyring``; the :class:`MessageBus` interface.

    Parameters
    ----------
    bind : (host, port) to receive on (and send from).
    peers : (host, port) of every other UAV (and ground station) to send to.
    identity : this computer's name and private key.
    keyring : the senders heard, with their roles and public keys.
    max_age_s : oldest send time stamp accepted (s, wall clock).
    max_rate_hz : most messages per second one sender puts on the link (more are dropped).
    wall : the wall clock (s since the epoch), shared by all UAVs.
    """

    def __init__(self, bind: tuple[str, int], peers, identity: Identity, keyring: Keyring, *,
                 max_age_s: float = 2.0, max_rate_hz: float = 20.0, wall: Callable[[], float] = time.time) -> None:
        if not (math.isfinite(max_rate_hz) and max_rate_hz > 0):
            raise CommsError(f"max_rate_hz must be finite and positive, got {max_rate_hz}")
        try:
            self._guard = ReplayGuard(max_age_s)
        except ValueError as e:
            raise CommsError(str(e)) from None
        self.identity = identity
        self.keyring = keyring
        self.max_age_s = max_age_s
        self.max_rate_hz = max_rate_hz
        self.wall = wall
        self.sockets = CommsSockets(tuple(bind), [tuple(p) for p in peers])
        self.peers = self.sockets.peers
        self.address = self.sockets.address
        self.stats = UdpLinkStats()
        self.enabled = True
        self._inbox: dict[str, list] = {}
        self._window: dict[str, list[float]] = {}
        self._seq = SendSequence()
        self._peer_epoch: dict[tuple[str, int], int] = {}
        self._hello_at: dict[tuple[str, int], float] = {}
        self._buckets: dict[tuple[str, tuple[str, int]], TokenBucket] = {}
        self._delivered_seq: dict[tuple[str, str], int] = {}
        self._verify_left = 0
        # The addresses whose aborts await an acknowledgement (a dict for its order, one entry each).
        self._ack_to: dict[tuple[str, int], None] = {}
        self.last_rx_t = -math.inf
        # The UAVs heard from, those heard saying they are in the air, and those of these that
        # have since said they are down.
        self._heard: set[str] = set()
        self._flown: set[str] = set()
        self._down: set[str] = set()
        self.aborts: list[OperatorAbort] = []

    # ------------------------------------------------------------------ MessageBus interface
    def register(self, name: str) -> None:
        if name != self.identity.name:
            raise CommsError(f"this bus speaks and hears as {self.identity.name!r}, not {name!r}")
        self._inbox.setdefault(name, [])

    def send(self, t: float, sender: str, msg: object) -> bool:
        """Send to every peer; False if the rate limit dropped it, the link is disabled, the
        message does not fit the schema (counted in ``send_invalid``) or no datagram went out."""
        if sender != self.identity.name:
            raise CommsError(f"this bus signs as {self.identity.name!r}, not {sender!r}")
        self.stats.sent += 1
        encoded = self._encode(msg)
        if encoded is None:
            return False
        window = [x for x in self._window.get(sender, []) if t - x < 1.0]
        if len(window) >= self.max_rate_hz:
            self._window[sender] = window
            self.stats.dropped_rate += 1
            return False
        window.append(t)
        self._window[sender] = window
        if not self.enabled:
            return False
        ok = False
        for p in self.peers:
            ok = self._send_to(p, t, encoded) or ok
        return ok

    def receive(self, t: float, name: str) -> list:
        """Messages delivered to ``name`` by mission time ``t`` (each once), times rewritten into
        the receiver's clock.  :class:`CommsError` once the bus is closed."""
        self._poll(t)
        box = self._inbox.setdefault(name, [])
        out, box[:] = list(box), []
        return out

    def acknowledge(self, t: float, state: str) -> None:
        """Answer every operator abort delivered since the last call with an :class:`AbortAck`
        giving the UAV's safety ``state`` (the runner calls it once it has acted on them)."""
        encoded = self._encode(AbortAck(t, self.identity.name, state))
        if encoded is not None:
            for addr in self._ack_to:
                self._send_to(addr, t, encoded)
        self._ack_to.clear()

    def close(self) -> None:
        self.sockets.close()

    @property
    def epoch(self) -> int:
        """This run's epoch, carried by every datagram it sends (peers echo it back)."""
        return self._seq.epoch

    # ------------------------------------------------------------------------------ sending
    def pack(self, t: float, msg: object, address: tuple[str, int], *, wall: float | None = None,
             seq: int | None = None) -> bytes:
        """The signed datagram of a message for ``address`` (public for tests and tools; ``wall``
        and ``seq`` override the send time and sequence number)."""
        return self._pack(t, encode_message(msg), address, wall, seq)

    def _pack(self, t: float, encoded: tuple[str, dict], address: tuple[str, int], wall: float | None,
              seq: int | None) -> bytes:
        ts = self.wall() if wall is None else wall
        seq = self._seq.next(ts) if seq is None else seq  # first: it may start a new epoch
        return pack(self.identity, Envelope(self.identity.name, *encoded, self.epoch, seq, ts, float(t),
                                            self._peer_epoch.get(address, 0)))

    def _encode(self, msg: object) -> tuple[str, dict] | None:
        """(type, fields) of a message to send; None, counted, where it does not fit the schema
        (:class:`CommsError` for what is no message at all: a programming error)."""
        try:
            return encode_message(msg)
        except SchemaError as e:
            self.stats.send_invalid += 1
            log.warning("not sent (it does not fit the comms schema): %s", e)
            return None

    def _send_to(self, address: tuple[str, int], t: float, encoded: tuple[str, dict]) -> bool:
        try:
            data = self._pack(t, encoded, address, None, None)
        except SchemaError as e:
            self.stats.send_invalid += 1
            log.warning("not sent: %s", e)
            return False
        if self.sockets.send(data, address):
            return True
        self.stats.send_errors += 1
        return False

    # ---------------------------------------------------------------------------- receiving
    def _poll(self, t: float) -> None:
        if self.sockets.closed:
            raise CommsError("the comms bus is closed")
        self._verify_left = OPEN_VERIFY_BUDGET
        for data, addr, from_peer in self.sockets.drain():
            if self.enabled:
                self._take(data, addr, from_peer, t)

    def _admit(self, data: bytes, addr: tuple[str, int], from_peer: bool) -> tuple[Sender, bytes] | None:
        """The sender and signed bytes of a datagram that passes the cheap checks and its
        signature's, in that order (None, counted, otherwise)."""
        try:
            name, sig, signed = split(data)
        except SchemaError:
            self.stats.rejected_malformed += 1
            return None
        if name == self.identity.name:
            return None  # our own, looped back
        sender = self.keyring.get(name)
        if sender is None:
            self.stats.rejected_unknown += 1
            return None
        if not sender.sends_from(addr):
            self.stats.rejected_forged += 1
            return None
        now = time.monotonic()
        bucket = self._buckets.get((name, addr))
        if bucket is None:
            rate = RX_RATE_FACTOR * self.max_rate_hz + 1.0 / HELLO_INTERVAL_S
            bucket = self._buckets[(name, addr)] = TokenBucket(rate, rate, now)
            _forget_oldest(self._buckets)
        if not bucket.take(now) or (not from_peer and self._verify_left <= 0):
            self.stats.dropped_flood += 1
            return None
        if not from_peer:
            self._verify_left -= 1
        if not sender.verify(sig, signed):
            self.stats.rejected_forged += 1
            return None
        return sender, signed

    def _take(self, data: bytes, addr: tuple[str, int], from_peer: bool, t: float) -> None:
        admitted = self._admit(data, addr, from_peer)
        if admitted is None:
            return
        sender, signed = admitted
        try:
            env = parse(sender.name, signed)
            cls = MESSAGE_TYPES.get(env.type)
            if cls is None:
                raise SchemaError(f"unknown message type {env.type!r}")
            if not sender.may_send(cls):
                self.stats.rejected_role += 1
                log.debug("%s (a %s) may not send %s: dropped", sender.name, sender.role, env.type)
                return
            msg = decode_message(env.type, env.body)
        except SchemaError as e:
            self.stats.rejected_malformed += 1
            log.debug("malformed datagram from %s: %s", sender.name, e)
            return
        if msg.sender != sender.name:
            self.stats.rejected_forged += 1
            return
        verdict = self._guard.check(env, self.wall(), self.epoch)
        if verdict in (Verdict.OK, Verdict.UNSYNCED):
            self._peer_epoch[addr] = env.epoch
            _forget_oldest(self._peer_epoch)
        if verdict == Verdict.UNSYNCED:
            self.stats.rejected_unsynced += 1
            self._hello(addr, t)
            return
        if verdict != Verdict.OK:
            counter = "rejected_malformed" if verdict == Verdict.IMPLAUSIBLE else f"rejected_{verdict.value}"
            setattr(self.stats, counter, getattr(self.stats, counter) + 1)
            return
        if sender.role in UAV_ROLES:
            self.last_rx_t = t
            self._heard.add(sender.name)
            if isinstance(msg, PeerStatus):
                self._note_status(msg)
        if isinstance(msg, Hello):
            return
        if isinstance(msg, OperatorAbort):
            self.aborts.append(msg)
            self._ack_to[addr] = None
            _forget_oldest(self._ack_to)
        self._deliver(self._localise(msg, env, t), sender.name)

    def _note_status(self, msg: PeerStatus) -> None:
        if msg.armed:
            self._flown.add(msg.sender)
            self._down.discard(msg.sender)
        elif msg.sender in self._flown:
            self._down.add(msg.sender)

    def uav_peers_landed(self) -> bool:
        """Every UAV heard from has flown and said since that it is down: its silence is the
        end of its mission, not a lost link."""
        return bool(self._heard) and self._down == self._heard

    def _hello(self, addr: tuple[str, int], t: float) -> None:
        now = time.monotonic()
        if now - self._hello_at.get(addr, -math.inf) >= HELLO_INTERVAL_S:
            self._hello_at[addr] = now
            _forget_oldest(self._hello_at)
            encoded = self._encode(Hello(t, self.identity.name))
            if encoded is not None:
                self._send_to(addr, t, encoded)

    def _localise(self, msg, env: Envelope, t: float):
        """The message with its time in the receiver's clock and its sequence number the
        receiver's count (the module's docstring says why)."""
        transit = self.wall() - env.ts
        age = max(0.0, env.t_send - float(msg.t)) + max(0.0, transit)
        changes = {"t": t - age}
        if any(f.name == "seq" for f in dataclasses.fields(msg)):
            key = (env.sender, env.type)
            changes["seq"] = self._delivered_seq[key] = self._delivered_seq.get(key, 0) + 1
        return dataclasses.replace(msg, **changes)

    def _deliver(self, msg: object, sender: str) -> None:
        for n, box in self._inbox.items():
            if n != sender:
                box.append(msg)
                self.stats.delivered += 1


def _forget_oldest(d: dict) -> None:
    while len(d) > TRACKED_ADDRESSES:
        del d[next(iter(d))]


def send_abort(peers, identity: Identity, keyring: Keyring, reason: str = "operator abort", *,
               bind: tuple[str, int] = ("0.0.0.0", 0), timeout_s: float = ABORT_TIMEOUT_S,
               max_age_s: float = 2.0) -> dict[str, str]:
    """Send an :class:`OperatorAbort` to every peer, repeated until each UAV of ``keyring`` has
    acknowledged it or ``timeout_s`` passed; returns {UAV name: its safety state} of those that
    confirmed."""
    expected = set(keyring.uavs())
    if not expected:
        raise CommsError("the senders list no UAV: nobody could confirm the abort")
    bus = UdpBus(bind, peers, identity, keyring, max_age_s=max_age_s, max_rate_hz=2.0 / ABORT_RESEND_S)
    bus.register(identity.name)
    confirmed: dict[str, str] = {}
    t0 = time.monotonic()
    next_send = t0
    try:
        while not expected <= set(confirmed):
            now = time.monotonic()
            if now - t0 > timeout_s:
                break
            t = now - t0
            if now >= next_send:
                bus.send(t, identity.name, OperatorAbort(t, identity.name, reason))
                next_send = now + ABORT_RESEND_S
            for m in bus.receive(t, identity.name):
                if isinstance(m, AbortAck) and m.sender in expected:
                    confirmed[m.sender] = m.state
            time.sleep(_ABORT_POLL_S)
    finally:
        bus.close()
    return confirmed
