"""Replay protection that holds across restarts of either side, with nothing stored on disk.

* **Epochs.**  Each bus draws a random epoch when it starts; its datagrams carry it with a
  sequence number.  A receiver keeps, per listed sender, the current epoch, the last sequence
  number and send time accepted in it, and the epochs it superseded.  A new epoch is the sender
  restarted, taken at once provided its send time is later than the last one accepted (a datagram
  of an earlier run is older by the sender's own clock); a superseded epoch is a replay.
* **Bounded sequence numbers.**  Within an epoch ``seq = max(last + 1, send time in us)``, so it
  increases and never leads its own send time by more than :data:`SEQ_LEAD_LIMIT_US`; a receiver
  refuses a seq further ahead.  One authenticated seq of 10**30 is refused, not taken as the new
  floor that would silence its sender.  A sender whose wall clock steps back further than the lead
  starts a new epoch.
* **The echo.**  Each datagram carries the addressee's epoch as the sender last heard it, and a
  receiver delivers only datagrams carrying its own.  A datagram captured before the receiver
  started carries an epoch of an earlier run, so a freshly started receiver refuses it whatever
  the clocks say.  It answers a datagram with a stale echo with a :class:`Hello` (at most
  :data:`HELLO_INTERVAL_S` apart per address) from which the sender learns its epoch: a restart
  costs one round trip.
* **Freshness.**  The send time must be finite and within ``max_age_s`` of the receiver's wall
  clock: a datagram held back and released later is refused.

Why a handshake rather than persisting the last sequence numbers: that needs on every UAV a
disk written at every message and surviving a crash, and is lost with the SD card; the echo
needs nothing stored.
"""

from __future__ import annotations

import enum
import math
import secrets
from collections import deque
from dataclasses import dataclass, field

from aircatch.mission.comms_schema import SEQ_LIMIT
from aircatch.mission.comms_wire import Envelope

# How far a sequence number may lead its datagram's send time (us): a sender would need to send
# over a million datagrams in a second to get there honestly (the rate limit is tens).
SEQ_LEAD_LIMIT_US = 1_000_000
# Superseded epochs remembered per sender: one per restart, and a datagram of an older one is
# stale by then anyway unless the sender restarted this often within max_age_s.
SUPERSEDED_EPOCHS = 16
# Most Hellos a bus sends to one address (s apart): one answers a round trip; more would turn a
# flood of replayed datagrams into a reflected one.
HELLO_INTERVAL_S = 0.1


def new_epoch() -> int:
    return secrets.randbelow(SEQ_LIMIT) + 1


class SendSequence:
    """A sender's epoch and sequence numbers."""

    def __init__(self) -> None:
        self.epoch = new_epoch()
        self._last = 0

    def next(self, wall: float) -> int:
        now_us = int(wall * 1e6)
        if self._last + 1 > now_us + SEQ_LEAD_LIMIT_US:
            self.epoch, self._last = new_epoch(), 0
        self._last = max(self._last + 1, now_us)
        return self._last


class Verdict(enum.Enum):
    OK = "ok"
    STALE = "stale"              # sent too long ago, or in the future, by the wall clocks
    REPLAYED = "replayed"        # a sequence number, send time or epoch already passed
    IMPLAUSIBLE = "implausible"  # a sequence number leading its send time too far
    UNSYNCED = "unsynced"        # does not carry our epoch: captured before we started, or the
                                 # sender has not heard us yet


@dataclass
class _Link:
    epoch: int
    seq: int
    ts: float
    superseded: deque = field(default_factory=lambda: deque(maxlen=SUPERSEDED_EPOCHS))


class ReplayGuard:
    """A receiver's replay state: what it accepted from each sender."""

    def __init__(self, max_age_s: float) -> None:
        if not (math.isfinite(max_age_s) and max_age_s > 0):
            raise ValueError(f"max_age_s must be finite and positive, got {max_age_s}")
        self.max_age_s = max_age_s
        self._links: dict[str, _Link] = {}

    def _fresh(self, env: Envelope, now_wall: float) -> Verdict:
        """The checks a datagram passes before its epoch may be learned: freshness, a plausible
        sequence number, not of a superseded or passed epoch."""
        if not abs(now_wall - env.ts) <= self.max_age_s:
            return Verdict.STALE
        if env.seq > int(env.ts * 1e6) + SEQ_LEAD_LIMIT_US:
            return Verdict.IMPLAUSIBLE
        link = self._links.get(env.sender)
        if link is not None:
            if env.epoch == link.epoch:
                if env.seq <= link.seq:
                    return Verdict.REPLAYED
            elif env.epoch in link.superseded or env.ts <= link.ts:
                return Verdict.REPLAYED
        return Verdict.OK

    def check(self, env: Envelope, now_wall: float, epoch: int) -> Verdict:
        """:meth:`_fresh`, then the echo against our own ``epoch`` (the one our datagrams carry);
        an accepted datagram becomes its sender's floor."""
        v = self._fresh(env, now_wall)
        if v != Verdict.OK:
            return v
        if env.echo != epoch:
            return Verdict.UNSYNCED
        link = self._links.get(env.sender)
        if link is None:
            self._links[env.sender] = _Link(env.epoch, env.seq, env.ts)
        else:
            if env.epoch != link.epoch:
                link.superseded.append(link.epoch)
                link.epoch = env.epoch
            link.seq, link.ts = env.seq, env.ts
        return Verdict.OK
