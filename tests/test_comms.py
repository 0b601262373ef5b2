"""The message bus: latency, loss, rate limit, broadcast; and stale or replayed reports."""

import numpy as np
import pytest

from aircatch.config.models import CommsConfig
from aircatch.messages import BallReport
from aircatch.mission.comms import MessageBus
from aircatch.perception.ball_perception import BallPerception


def _bus(**kw):
    bus = MessageBus(CommsConfig(**kw), np.random.default_rng(0))
    for n in ("a", "b", "c"):
        bus.register(n)
    return bus


def _report(t, seq, p=(1.0, 2.0, 3.0)):
    return BallReport(t, "a", np.array(p), np.zeros(3), np.eye(3) * 0.01, seq)


def test_messages_arrive_after_the_latency_to_everyone_but_the_sender():
    bus = _bus(latency_s=0.1, latency_jitter_s=0.0, drop_rate=0.0)
    assert bus.send(1.0, "a", "hello")
    assert bus.receive(1.05, "b") == []
    assert bus.receive(1.1, "b") == ["hello"]
    assert bus.receive(1.2, "b") == []
    assert bus.receive(1.2, "c") == ["hello"]
    assert bus.receive(1.2, "a") == []


def test_drop_rate_is_honoured_and_rate_limit_drops_excess():
    bus = _bus(latency_s=0.0, latency_jitter_s=0.0, drop_rate=0.3, max_rate_hz=1000.0)
    sent = sum(bus.send(i * 0.01, "a", i) for i in range(2000))
    assert sent / 2000 == pytest.approx(0.7, abs=0.04)
    bus = _bus(latency_s=0.0, latency_jitter_s=0.0, drop_rate=0.0, max_rate_hz=5.0)
    ok = [bus.send(i * 0.05, "a", i) for i in range(20)]  # 20 Hz for 1 s
    assert sum(ok) == 5 and bus.stats.dropped_rate == 15


def test_link_down_delivers_nothing():
    bus = _bus(drop_rate=0.0)
    bus.enabled = False
    assert not bus.send(0.0, "a", "x")
    assert bus.receive(10.0, "b") == []


def test_stale_and_replayed_reports_are_rejected():
    bp = BallPerception(0.18)
    assert bp.ingest_report(_report(10.0, seq=1), now=10.1, stale_s=3.0)
    assert not bp.ingest_report(_report(10.0, seq=1), now=10.2, stale_s=3.0)  # replay
    assert not bp.ingest_report(_report(5.0, seq=2), now=10.2, stale_s=3.0)  # stale
    assert bp.reports_used == 1 and bp.reports_rejected == 2
    p, _, _ = bp.world.estimate(10.1)
    assert np.allclose(p, [1.0, 2.0, 3.0], atol=1e-6)
