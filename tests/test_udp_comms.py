"""UDP comms between UAVs: the message bus's interface over loopback, authenticated; forged,
tampered, replayed and stale reports are rejected and counted."""

import time

import numpy as np
import pytest

from aircatch.messages import BallReport, GrabReport
from aircatch.mission.udp_comms import (
    CommsError, OperatorAbort, PeerStatus, UdpBus, parse_address, seal, send_abort)
from aircatch.perception.ball_perception import BallPerception

KEY = b"correct horse battery staple"


@pytest.fixture
def pair():
    a = UdpBus(("127.0.0.1", 0), [], KEY)
    b = UdpBus(("127.0.0.1", 0), [], KEY)
    a.peers, b.peers = [b.address], [a.address]
    a.register("tracker")
    b.register("grabber")
    yield a, b
    a.close()
    b.close()


def _report(t=1.0, seq=1, sender="tracker"):
    return BallReport(t, sender, np.array([10.0, 1.0, 6.4]), np.array([1.0, 0.0, 0.0]), np.eye(3) * 0.04, seq)


def _recv(bus, name, t=0.0, n=1, timeout=2.0):
    out, end = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        out += bus.receive(t, name)
        time.sleep(0.005)
    return out


def test_typed_messages_arrive_intact_with_times_in_the_receivers_clock(pair):
    a, b = pair
    # The report is valid at the sender's t = 4.8, sent at 5.0: 0.2 s old when it leaves.
    assert a.send(5.0, "tracker", _report(t=4.8, seq=7))
    assert a.send(5.0, "tracker", GrabReport(5.0, "tracker", False, 1))
    got = _recv(b, "grabber", t=100.0, n=2)
    r, g = got
    assert isinstance(r, BallReport) and isinstance(g, GrabReport)
    assert r.sender == "tracker" and r.seq == 7
    assert np.array_equal(r.p_W, [10.0, 1.0, 6.4]) and np.array_equal(r.cov_p, np.eye(3) * 0.04)
    assert 99.7 < r.t <= 99.8 + 1e-9  # 100 - 0.2 - transit
    assert b.stats.delivered == 2 and b.stats.rejected == 0
    assert b.last_rx_t == 100.0


def test_the_agents_perception_takes_udp_reports_like_bus_reports(pair):
    a, b = pair
    bp = BallPerception(0.18)
    a.send(3.0, "tracker", _report(t=3.0, seq=1))
    (r,) = _recv(b, "grabber", t=10.0)
    assert bp.ingest_report(r, 10.0, stale_s=3.0)
    assert bp.world.initialised


def test_forged_and_tampered_reports_are_rejected(pair):
    a, b = pair
    evil = UdpBus(("127.0.0.1", 0), [b.address], b"not the shared key at all")
    try:
        evil.send(1.0, "tracker", _report())
    finally:
        evil.close()
    good = a.pack(1.0, "tracker", _report(), seq=10 ** 18)
    tampered = good.replace(b"10.0", b"11.0")
    assert tampered != good
    a.sock.sendto(tampered, b.address)
    a.sock.sendto(b"garbage", b.address)
    # A sender name that disagrees with the message's own is forged too.
    a.sock.sendto(a.pack(1.0, "grabber2", _report(sender="tracker"), seq=10 ** 18 + 1), b.address)
    time.sleep(0.1)
    assert b.receive(2.0, "grabber") == []
    assert b.stats.rejected_forged == 3 and b.stats.rejected_malformed == 1
    assert b.stats.delivered == 0


def test_replayed_and_stale_reports_are_rejected(pair):
    a, b = pair
    d1 = a.pack(1.0, "tracker", _report(seq=1), seq=1000)
    a.sock.sendto(d1, b.address)
    assert len(_recv(b, "grabber")) == 1
    a.sock.sendto(d1, b.address)  # the same datagram again
    a.sock.sendto(a.pack(1.0, "tracker", _report(seq=2), seq=999), b.address)  # an older sequence
    old = a.pack(1.0, "tracker", _report(seq=3), seq=2000, wall=time.time() - 60.0)  # recorded long ago
    a.sock.sendto(old, b.address)
    time.sleep(0.1)
    assert b.receive(2.0, "grabber") == []
    assert b.stats.rejected_replayed == 2 and b.stats.rejected_stale == 1


def test_restarted_sender_is_not_a_replayer(pair):
    a, b = pair
    a.send(1.0, "tracker", _report(seq=1))
    assert len(_recv(b, "grabber")) == 1
    time.sleep(0.002)
    a2 = UdpBus(("127.0.0.1", 0), [b.address], KEY)  # the tracker's process restarted
    try:
        assert a2.send(0.5, "tracker", _report(t=0.5, seq=1))
        assert len(_recv(b, "grabber")) == 1
    finally:
        a2.close()


def test_rate_limit_and_disabled_link(pair):
    a, b = pair
    a.max_rate_hz = 5
    ok = [a.send(i * 0.05, "tracker", _report(seq=i)) for i in range(20)]
    assert sum(ok) == 5 and a.stats.dropped_rate == 15
    a.enabled = False
    assert not a.send(10.0, "tracker", _report(seq=99))


def test_operator_abort_and_peer_status(pair):
    a, b = pair
    a.send(1.0, "tracker", PeerStatus(1.0, "tracker", "track_ball", True))
    assert send_abort([b.address], KEY, "test abort", bind=("127.0.0.1", 0)) == 3
    got = _recv(b, "grabber", n=4)
    assert any(isinstance(m, PeerStatus) and m.state == "track_ball" for m in got)
    assert b.aborts and isinstance(b.aborts[0], OperatorAbort) and b.aborts[0].reason == "test abort"


def test_bad_inputs():
    with pytest.raises(CommsError, match="at least 16"):
        UdpBus(("127.0.0.1", 0), [], b"short")
    with pytest.raises(CommsError):
        parse_address("nohost")
    bus = UdpBus(("127.0.0.1", 0), [], KEY)
    try:
        with pytest.raises(CommsError, match="not a message"):
            bus.send(0.0, "x", "a string")
    finally:
        bus.close()
    assert seal(KEY, b"x").startswith(b"ACM1")
