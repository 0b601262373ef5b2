"""UDP comms between UAVs: the message bus's interface over loopback, each sender signing with its
own key; forged, tampered, replayed, stale, unsynced and out-of-role datagrams are rejected and
counted, and the links survive restarts of either side."""

import base64
import json
import threading
import time

import numpy as np
import pytest
from comms_fakes import KEYS, bus, free_ports, identity, keyring, receive_until

from aircatch.errors import CommsError
from aircatch.messages import BallReport, OperatorAbort, PeerStatus
from aircatch.mission.comms_keys import Identity, load_private_key, load_public_key, public_text
from aircatch.mission.comms_wire import frame
from aircatch.mission.udp_comms import UdpBus, UdpLinkStats, parse_address, send_abort
from aircatch.perception.ball_perception import BallPerception


@pytest.fixture
def pair():
    """The tracker and the grabber, each listing the other (and the operator), synced."""
    ta, ga = free_ports(2)
    a = bus("tracker", "grabber", "operator", port=ta[1], peers=[ga])
    b = bus("grabber", "tracker", "operator", port=ga[1], peers=[ta])
    sync(a, b)
    yield a, b
    a.close()
    b.close()


def sync(a, b):
    """The handshake: a datagram each way (refused as unsynced, answered with Hellos)."""
    end = time.monotonic() + 2.0
    while (a._peer_epoch.get(b.address) != b.epoch or b._peer_epoch.get(a.address) != a.epoch) \
            and time.monotonic() < end:
        a.send(0.0, a.identity.name, PeerStatus(0.0, a.identity.name, "", False))
        b.send(0.0, b.identity.name, PeerStatus(0.0, b.identity.name, "", False))
        receive_until(a, a.identity.name, timeout=0.05, pump=[b])
    receive_until(b, b.identity.name, timeout=0.05, pump=[a])  # the Hellos
    assert a._peer_epoch.get(b.address) == b.epoch and b._peer_epoch.get(a.address) == a.epoch
    a.stats, b.stats = UdpLinkStats(), UdpLinkStats()


def _report(t=1.0, seq=1, sender="tracker", p=(10.0, 1.0, 6.4)):
    return BallReport(t, sender, np.array(p), np.array([1.0, 0.0, 0.0]), np.eye(3) * 0.04, seq)


def test_typed_messages_arrive_intact_with_times_in_the_receivers_clock(pair):
    a, b = pair
    # The report is valid at the sender's t = 4.8, sent at 5.0: 0.2 s old when it leaves.
    assert a.send(5.0, "tracker", _report(t=4.8, seq=7))
    got = receive_until(b, "grabber", t=100.0)
    (r,) = [m for m in got if isinstance(m, BallReport)]
    assert r.sender == "tracker"
    assert r.seq == 1  # the receiver's count of the tracker's reports
    assert np.array_equal(r.p_W, [10.0, 1.0, 6.4]) and np.array_equal(r.cov_p, np.eye(3) * 0.04)
    assert 99.7 < r.t <= 99.8 + 1e-9  # 100 - 0.2 - transit
    assert b.stats.delivered == 1
    assert b.last_rx_t == 100.0


def test_the_agents_perception_takes_udp_reports_like_bus_reports(pair):
    a, b = pair
    bp = BallPerception(0.18)
    a.send(3.0, "tracker", _report(t=3.0, seq=1))
    (r,) = receive_until(b, "grabber", t=10.0)
    assert bp.ingest_report(r, 10.0, stale_s=3.0)
    assert bp.world.initialised


def test_forged_tampered_and_unlisted_senders_are_rejected(pair):
    a, b = pair
    mallory = UdpBus(("127.0.0.1", 0), [b.address], identity("mallory"), a.keyring)
    try:
        mallory.register("mallory")
        mallory.send(1.0, "mallory", _report(sender="mallory"))  # not listed by the grabber
    finally:
        mallory.close()
    good = a.pack(1.0, _report(), b.address)
    tampered = good.replace(b"10.0", b"11.0")
    assert tampered != good
    a.sockets.send(tampered, b.address)
    a.sockets.send(b"garbage", b.address)
    # The tracker's key cannot speak as another listed sender...
    as_operator = Identity("operator", KEYS["tracker"])
    a.sockets.send(frame(as_operator, good[4 + 1 + len("tracker") + 64:]), b.address)
    # ...nor put another name in the message than its own.
    a.sockets.send(a.pack(1.0, _report(sender="grabber"), b.address), b.address)
    time.sleep(0.1)
    assert b.receive(2.0, "grabber") == []
    assert b.stats.rejected_unknown == 1
    assert b.stats.rejected_forged == 3 and b.stats.rejected_malformed == 1
    assert b.stats.delivered == 0 and b.last_rx_t == 0.0  # set by the handshake only


def test_a_sender_is_tied_to_its_address_when_one_is_listed():
    ta, ga = free_ports(2)
    b = UdpBus(ga, [ta], identity("grabber"), keyring("tracker", hosts={"tracker": ("127.0.0.1", ta[1])}))
    a = bus("tracker", "grabber", port=ta[1], peers=[ga])
    elsewhere = bus("tracker", "grabber", peers=[ga])  # the tracker's key, from another port
    try:
        b.register("grabber")
        elsewhere.send(1.0, "tracker", _report())
        a.send(1.0, "tracker", _report())
        receive_until(b, "grabber", timeout=0.3, pump=[a])
        assert b.stats.rejected_forged == 1 and b.stats.rejected_unsynced == 1  # a: not heard us yet
    finally:
        for x in (a, b, elsewhere):
            x.close()


def test_only_the_operator_may_abort(pair):
    a, b = pair
    # The tracker's own, correctly signed abort: not a message its role may send.
    a.sockets.send(a.pack(1.0, OperatorAbort(1.0, "tracker", "forged"), b.address), b.address)
    time.sleep(0.1)
    assert b.receive(2.0, "grabber") == [] and b.aborts == []
    assert b.stats.rejected_role == 1


def test_replayed_stale_and_non_finite_times_are_rejected(pair):
    a, b = pair
    d1 = a.pack(1.0, _report(seq=1), b.address)
    a.sockets.send(d1, b.address)
    assert len(receive_until(b, "grabber")) == 1
    a.sockets.send(d1, b.address)  # the same datagram again
    old = a.pack(1.0, _report(seq=3), b.address, wall=time.time() - 60.0)  # recorded long ago
    a.sockets.send(old, b.address)
    future = a.pack(1.0, _report(seq=4), b.address, wall=time.time() + 60.0)
    a.sockets.send(future, b.address)
    env = json.loads(d1[4 + 1 + len("tracker") + 64:])
    for ts in ("NaN", "Infinity", "1e400", "1" + "0" * 400):
        raw = json.dumps({**env, "seq": env["seq"] + 10}).replace(json.dumps(env["ts"]), ts, 1)
        a.sockets.send(frame(identity("tracker"), raw.encode()), b.address)
    time.sleep(0.1)
    assert b.receive(2.0, "grabber") == []
    assert b.stats.rejected_replayed == 1 and b.stats.rejected_stale == 2
    assert b.stats.rejected_malformed == 4


def test_one_huge_sequence_number_does_not_silence_its_sender(pair):
    a, b = pair
    for seq in (10 ** 30, 2 ** 62):
        a.sockets.send(a.pack(1.0, _report(), b.address, seq=seq), b.address)
    assert a.send(1.0, "tracker", _report())
    assert len(receive_until(b, "grabber")) == 1
    assert b.stats.rejected_malformed == 2


def test_a_restarted_tracker_is_heard_within_a_second(pair):
    a, b = pair
    bp = BallPerception(0.18)
    for k in range(1, 30):  # reports 1..29 used, the last at t = 2.9
        a.send(0.1 * k, "tracker", _report(t=0.1 * k, seq=k))
        for r in receive_until(b, "grabber", t=0.1 * k):
            assert bp.ingest_report(r, 0.1 * k, stale_s=3.0)
    assert bp.reports_used == 29
    address = a.address
    a.close()
    # The tracker's process restarts on the same port: its own report count starts again at 1.
    a2 = bus("tracker", "grabber", port=address[1], peers=[b.address])
    try:
        t_restart, used = 3.0, bp.reports_used
        for k in range(1, 6):  # 5 Hz reports, as the tracker sends them
            t = t_restart + 0.2 * k
            a2.send(t, "tracker", _report(t=t, seq=k, p=(11.0, 1.0, 6.4)))
            for r in receive_until(b, "grabber", t=t, timeout=0.3, pump=[a2]):
                bp.ingest_report(r, t, stale_s=3.0)
            if bp.reports_used > used:
                break
        assert bp.reports_used > used and t - t_restart <= 1.0
        assert b.stats.rejected_replayed == 0
    finally:
        a2.close()


def test_a_restarted_receiver_refuses_what_was_captured_before(pair):
    a, b = pair
    captured = [a.pack(1.0, _report(), b.address)]
    op = UdpBus(("127.0.0.1", 0), [b.address], identity("operator"), b.keyring)
    try:
        op._peer_epoch[b.address] = b.epoch  # the operator's abort, as it went out to this run
        captured.append(op.pack(1.0, OperatorAbort(1.0, "operator", "old"), b.address))
    finally:
        op.close()
    for d in captured:
        a.sockets.send(d, b.address)
    assert len(receive_until(b, "grabber", n=2)) == 2 and len(b.aborts) == 1
    port = b.address[1]
    b.close()
    b2 = bus("grabber", "tracker", "operator", port=port, peers=[a.address])
    try:
        for d in captured:  # replayed at once, well within max_age_s
            a.sockets.send(d, b2.address)
        time.sleep(0.1)
        assert b2.receive(2.0, "grabber") == [] and b2.aborts == []
        assert b2.stats.rejected_unsynced == 2
    finally:
        b2.close()


def test_only_listed_uavs_keep_the_lost_comms_failsafe_quiet():
    ga, = free_ports(1)
    b = bus("grabber", "tracker", "operator", port=ga[1])
    op = bus("operator", "grabber", peers=[ga])
    try:
        for _ in range(3):
            op.send(1.0, "operator", OperatorAbort(1.0, "operator", "x"))
            receive_until(b, "grabber", timeout=0.2, pump=[op])
        assert b.aborts and b.last_rx_t == -np.inf
    finally:
        b.close()
        op.close()


def test_peers_that_flew_and_said_they_are_down_are_no_longer_a_link_to_watch(pair):
    a, b = pair
    def status(t, armed):
        a.send(t, "tracker", PeerStatus(t, "tracker", "track_ball" if armed else "done", armed))
        receive_until(b, "grabber", t=t, timeout=0.2)
    status(1.0, False)       # on the ground before its take-off: its silence would be a loss
    assert not b.uav_peers_landed()
    status(2.0, True)
    assert not b.uav_peers_landed()
    status(3.0, False)       # landed after flying: its run ends
    assert b.uav_peers_landed()
    status(4.0, True)        # in the air again
    assert not b.uav_peers_landed()


def test_rate_limit_and_disabled_link(pair):
    a, b = pair
    a.max_rate_hz = 5
    ok = [a.send(10 + i * 0.05, "tracker", _report(seq=i)) for i in range(20)]
    assert sum(ok) == 5 and a.stats.dropped_rate == 15
    a.enabled = False
    assert not a.send(20.0, "tracker", _report(seq=99))


def test_a_message_that_does_not_fit_the_schema_is_not_sent(pair):
    a, b = pair
    assert not a.send(1.0, "tracker", _report(p=(1e308, 0.0, 0.0)))
    assert a.stats.send_invalid == 1


def test_abort_is_acknowledged_by_the_uavs_that_took_it():
    ta, ga = free_ports(2)
    uavs = [bus("tracker", "operator", port=ta[1]), bus("grabber", "operator", port=ga[1])]
    stop = threading.Event()

    def runner(u):  # as the onboard runner does: poll, act on the abort, acknowledge
        while not stop.is_set():
            u.receive(0.0, u.identity.name)
            if u.aborts:
                u.acknowledge(0.0, "aborted")
            time.sleep(0.01)

    threads = [threading.Thread(target=runner, args=(uavs[0],))]  # the grabber is not listening
    for th in threads:
        th.start()
    try:
        confirmed = send_abort([ta, ga], identity("operator"), keyring("tracker", "grabber"), "test abort",
                               bind=("127.0.0.1", 0), timeout_s=1.5)
        assert confirmed == {"tracker": "aborted"}
        assert uavs[0].aborts[0].reason == "test abort"
    finally:
        stop.set()
        for th in threads:
            th.join()
        for u in uavs:
            u.close()


def test_receive_after_close_raises_at_once():
    b = bus("grabber", "tracker")
    b.close()
    with pytest.raises(CommsError, match="closed"):
        b.receive(0.0, "grabber")


def test_keys_bad_and_weak():
    for text in (" " * 16, "short", base64.b64encode(b" " * 32).decode(), base64.b64encode(bytes(32)).decode(),
                 base64.b64encode(bytes(range(8)) * 4).decode()):
        with pytest.raises(CommsError):
            load_private_key(text, "comms.key")
    with pytest.raises(CommsError, match="PEM"):
        load_public_key("-----BEGIN PUBLIC KEY-----\nnope\n-----END PUBLIC KEY-----", "x")
    assert public_text(load_public_key(public_text(KEYS["tracker"]), "x")) == public_text(KEYS["tracker"])


def test_bad_inputs():
    with pytest.raises(CommsError):
        parse_address("nohost")
    with pytest.raises(CommsError, match="max_age_s"):
        bus("grabber", "tracker", max_age_s=float("inf"))
    b = bus("grabber", "tracker")
    try:
        with pytest.raises(CommsError, match="not a message"):
            b.send(0.0, "grabber", "a string")
        with pytest.raises(CommsError, match="signs as"):
            b.send(0.0, "tracker", _report())
        with pytest.raises(CommsError, match="address in use|Address already in use"):
            bus("grabber", "tracker", port=b.address[1])
    finally:
        b.close()
