"""The in-simulation message bus between our UAVs' agents: typed, time-stamped messages with
latency, jitter, loss and a per-sender rate limit, all from the scenario and a seeded generator."""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, field

import numpy as np

from aircatch.config.models import CommsConfig


@dataclass(order=True)
class _InFlight:
    deliver_t: float
    order: int
    sender: str = field(compare=False)
    msg: object = field(compare=False)


@dataclass
class LinkStats:
    sent: int = 0
    dropped_loss: int = 0
    dropped_rate: int = 0
    delivered: int = 0


class MessageBus:
    """Broadcast bus: every message goes to every agent but its sender.

    ``send`` at simulation time t schedules delivery at t + latency (+ jitter); ``receive``
    returns, in delivery order, what has arrived for an agent by time t.
    """

    def __init__(self, cfg: CommsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self._queue: list[_InFlight] = []
        self._order = itertools.count()
        self._inbox: dict[str, list] = {}
        self._window: dict[str, list[float]] = {}
        self.stats = LinkStats()
        self.enabled = True

    def register(self, name: str) -> None:
        self._inbox.setdefault(name, [])
        self._window.setdefault(name, [])

    def send(self, t: float, sender: str, msg: object) -> bool:
        """Put a message on the link; False if it was dropped (loss, rate limit, link down)."""
        self.stats.sent += 1
        window = [x for x in self._window.get(sender, []) if t - x < 1.0]
        if len(window) >= self.cfg.max_rate_hz:
            self._window[sender] = window
            self.stats.dropped_rate += 1
            return False
        window.append(t)
        self._window[sender] = window
        if not self.enabled or self.rng.random() < self.cfg.drop_rate:
            self.stats.dropped_loss += 1
            return False
        delay = self.cfg.latency_s + abs(self.rng.normal(0.0, self.cfg.latency_jitter_s)) \
            if self.cfg.latency_jitter_s > 0 else self.cfg.latency_s
        heapq.heappush(self._queue, _InFlight(t + delay, next(self._order), sender, msg))
        return True

    def _deliver(self, t: float) -> None:
        while self._queue and self._queue[0].deliver_t <= t:
            item = heapq.heappop(self._queue)
            for name, box in self._inbox.items():
                if name != item.sender:
                    box.append(item.msg)
                    self.stats.delivered += 1

    def receive(self, t: float, name: str) -> list:
        """Messages delivered to ``name`` by time t (each once)."""
        self._deliver(t)
        box = self._inbox.setdefault(name, [])
        out, box[:] = list(box), []
        return out
