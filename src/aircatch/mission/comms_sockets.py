"""The network comms' UDP sockets, and a receive loop that stays bounded under a flood.

A single UDP socket shares one kernel queue among every source: a flood of junk fills it faster
than any Python loop drains it (some 800,000 datagrams a second on loopback), and the kernel then
drops the real peer's datagrams with the junk.  So on Linux each peer gets a socket of its own,
bound to the comms port with ``SO_REUSEPORT`` and connected to the peer: the kernel queues the
peer's datagrams there and everything else on the open socket, and a flood from elsewhere never
touches the peer's queue.  Elsewhere (no ``SO_REUSEPORT`` with Linux's semantics) one socket
hears all.

Each poll drains at most :data:`PEER_DRAIN_BUDGET` datagrams from each peer's socket and
:data:`OPEN_DRAIN_BUDGET` from the open one, so a flood costs a bounded time per poll and the
mission loop runs on.  ``SO_REUSEPORT`` would let a second process of the same user share the
port; a plain bind of the address first makes that an "address in use" error, as before.
"""

from __future__ import annotations

import logging
import socket
import sys
from collections.abc import Iterator

from aircatch.errors import CommsError
from aircatch.mission.comms_wire import MAX_DATAGRAM

log = logging.getLogger("aircatch.comms")

# Datagrams read from one peer's socket per poll: a peer sends tens a second and the runner polls
# at the guidance rate (20 Hz), so this drains several seconds of a backlog (a stalled loop) at once.
PEER_DRAIN_BUDGET = 64
# Datagrams read from the open socket per poll (the operator's, and anything else): rejecting
# one that is not ours costs a few microseconds, so this is about a millisecond a poll.
OPEN_DRAIN_BUDGET = 256
# Receive buffer asked of each socket (bytes): some 800 datagrams of a few hundred bytes (the
# kernel counts 1-2 KB for each), tens of seconds of a peer at its rate limit, so a stalled loop
# loses none of them.  The kernel caps it at net.core.rmem_max (often 208 KiB).
RCVBUF_BYTES = 1 << 20
_SHARED_PORT = sys.platform.startswith("linux") and hasattr(socket, "SO_REUSEPORT")


def resolve(address: tuple[str, int]) -> tuple[str, int]:
    """(IPv4 address, port) of a (host, port), as the source addresses of datagrams read."""
    try:
        return socket.gethostbyname(address[0]), int(address[1])
    except OSError as e:
        raise CommsError(f"cannot resolve {address[0]}: {e}") from None


def _socket(shared: bool) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if shared:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    except OSError as e:  # a platform refusing the size keeps its default
        log.debug("SO_RCVBUF %d refused: %s", RCVBUF_BYTES, e)
    s.setblocking(False)
    return s


class CommsSockets:
    """The open socket bound to ``bind`` and one connected socket per peer (Linux)."""

    def __init__(self, bind: tuple[str, int], peers: list[tuple[str, int]]) -> None:
        host, port = bind
        self.peers = [resolve(p) for p in peers]
        self._open: list[socket.socket] = []
        try:
            if _SHARED_PORT:
                # Claim the address exclusively first: a shared bind would succeed beside another
                # process on the port and split the traffic silently.
                probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._open.append(probe)
                probe.bind((host, port))
                port = probe.getsockname()[1]
                probe.close()
                self._open.clear()
            self.main = _socket(_SHARED_PORT)
            self._open.append(self.main)
            self.main.bind((host, port))
            self._peer_socks: dict[tuple[str, int], socket.socket] = {}
            if _SHARED_PORT:
                for p in self.peers:
                    if p not in self._peer_socks:
                        s = _socket(True)
                        self._open.append(s)
                        s.bind((host, port))
                        s.connect(p)
                        self._peer_socks[p] = s
        except OSError as e:
            self.close()
            raise CommsError(f"cannot listen on udp {host}:{bind[1]}: {e}") from None
        self.address = self.main.getsockname()
        self.closed = False

    def send(self, data: bytes, address: tuple[str, int]) -> bool:
        """One datagram to ``address``; False where the network refused it."""
        s = self._peer_socks.get(address)
        try:
            if s is not None:
                s.send(data)
            else:
                self.main.sendto(data, address)
            return True
        except OSError as e:
            log.debug("send to %s failed: %s", address, e)
            return False

    def drain(self) -> Iterator[tuple[bytes, tuple[str, int], bool]]:
        """(datagram, source address, from a peer's own socket) read now, within the budgets."""
        for s in list(self._peer_socks.values()):
            for data, addr in self._read(s, PEER_DRAIN_BUDGET):
                yield data, addr, True
        for data, addr in self._read(self.main, OPEN_DRAIN_BUDGET):
            yield data, addr, False

    def _read(self, s: socket.socket, budget: int) -> Iterator[tuple[bytes, tuple[str, int]]]:
        for _ in range(budget):
            if self.closed:
                return
            try:
                data, addr = s.recvfrom(MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                # An ICMP port-unreachable from a peer not up yet, reported once per datagram it
                # answered: counted against the budget, then the queue is read on.
                continue
            except OSError as e:
                log.warning("comms socket failed: %s", e)
                return
            yield data, addr

    def close(self) -> None:
        self.closed = True
        for s in self._open:
            s.close()
        self._open.clear()


class TokenBucket:
    """``rate`` datagrams a second on average, ``burst`` at once."""

    def __init__(self, rate: float, burst: float, now: float) -> None:
        self.rate, self.burst = rate, burst
        self.tokens, self.t = burst, now

    def take(self, now: float) -> bool:
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True
