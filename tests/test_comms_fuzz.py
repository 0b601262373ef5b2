"""Fuzzing the comms decoder with datagrams correctly signed by a listed sender (a peer gone bad,
or broken): whatever the payload, nothing raises out of the bus, and what it delivers fits the
schema, so nothing non-finite or misshapen reaches perception or the separation guard."""

import json
import math
import random
import time

import numpy as np
import pytest
from comms_fakes import bus, free_ports, identity

from aircatch.config.models import SeparationConfig
from aircatch.messages import BallReport, GrabReport, PeerState, PeerStatus
from aircatch.mission.comms_schema import POSITION_LIMIT_M, SPEED_LIMIT_MPS
from aircatch.mission.comms_wire import frame
from aircatch.mission.separation import PeerTable
from aircatch.perception.ball_perception import BallPerception

N_RANDOM = 600
WEIRD = [None, True, False, 0, -1, 1e308, -1e308, 1e-320, 10 ** 30, 2 ** 64, "abc", "", "NaN", [], {}, [1.0],
         [[1.0]], [1.0, 2.0], [1.0, 2.0, 3.0], [[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]], [[1.0, 2.0, 3.0]] * 3,
         {"nd": [1.0, 2.0, 3.0]}, "x" * 5000, "a\nb", [float("1e300")] * 3, 3.5, -0.0]
# Raw JSON fragments json.dumps would not write.
RAW = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400", "1" + "0" * 400, "[" * 3000 + "]" * 3000,
       "1" + "0" * 5000, '"\\ud800"']


@pytest.fixture
def link():
    ta, ga = free_ports(2)
    # A generous rate limit: this test is of the decoder, not of the flood protection.
    a = bus("tracker", "grabber", port=ta[1], peers=[ga], max_rate_hz=1000.0)
    b = bus("grabber", "tracker", port=ga[1], peers=[ta], max_rate_hz=1000.0)
    a._peer_epoch[b.address] = b.epoch
    yield a, b
    a.close()
    b.close()


def _base(a, b, rng):
    # A GrabReport too: the tracker's role may not send it, whatever its fields.
    msgs = [BallReport(1.0, "tracker", np.array([3.0, 1.0, 6.0]), np.array([1.0, 0.0, 0.0]), np.eye(3) * 0.01, 1),
            PeerState(1.0, "tracker", np.array([3.0, 1.0, 6.0]), np.zeros(3), False, 1),
            PeerStatus(1.0, "tracker", "track_ball", True), GrabReport(1.0, "tracker", True, 1)]
    d = a.pack(1.0, rng.choice(msgs), b.address)
    return json.loads(d[4 + 1 + len("tracker") + 64:])


def _mutate(env, rng):
    """A valid envelope with one to three fields (of the envelope or its body) made weird."""
    env = json.loads(json.dumps(env))
    raw = None
    for _ in range(rng.randint(1, 3)):
        target = env["body"] if rng.random() < 0.7 and isinstance(env["body"], dict) else env
        key = rng.choice(sorted(target) + ["extra"])
        value = target.get(key)
        if rng.random() < 0.4 and isinstance(value, (float, list)):
            # A number in or out of its plausible range (positions, velocities, covariances).
            target[key] = json.loads(json.dumps(value), parse_float=lambda _: rng.uniform(-1500.0, 1500.0)
                                     if rng.random() < 0.3 else rng.uniform(-50.0, 50.0))
        elif rng.random() < 0.2:
            raw = (key, rng.choice(RAW))
            target[key] = "@RAW@"
        elif rng.random() < 0.1 and key in target:
            del target[key]
        else:
            target[key] = rng.choice(WEIRD)
    text = json.dumps(env)
    if raw is not None:
        text = text.replace('"@RAW@"', raw[1], 1)
    if rng.random() < 0.05:  # random bytes, valid UTF-8 or not
        text = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))).decode("latin-1")
        return text.encode("latin-1")
    return text.encode()


def _check_delivered(msg):
    for name in ("p_W", "v_W"):
        v = getattr(msg, name, None)
        if v is not None:
            assert isinstance(v, np.ndarray) and v.shape == (3,) and np.isfinite(v).all()
            assert np.abs(v).max() <= (POSITION_LIMIT_M if name == "p_W" else SPEED_LIMIT_MPS)
    if isinstance(msg, BallReport):
        assert msg.cov_p.shape == (3, 3) and np.linalg.eigvalsh(msg.cov_p).min() > 0
    assert isinstance(msg.t, float) and math.isfinite(msg.t)
    assert isinstance(msg.sender, str)


def test_signed_garbage_never_raises_and_never_delivers_a_non_finite_value(link):
    a, b = link
    rng = random.Random(14)
    sent = 0
    perception, peers = BallPerception(0.18), PeerTable(SeparationConfig())
    delivered = []
    # The adversarial cases of the issue first, then random mutations of valid envelopes.
    env = _base(a, b, rng)
    cases = []
    for field, value in [("seq", "Infinity"), ("seq", "1e400"), ("ts", "1" + "0" * 400), ("body", "[" * 3000 + "]" * 3000)]:
        e = dict(env)
        e[field] = "@RAW@"
        cases.append(json.dumps(e).replace('"@RAW@"', value).encode())
    report = json.loads(json.dumps(_base(a, b, random.Random(0))))
    for t in ("abc", None):
        cases.append(json.dumps({**report, "type": "GrabReport",
                                 "body": {"t": t, "sender": "tracker", "grabbed": True, "seq": 1}}).encode())
    for p, cov in (([1.0, 2.0, 3.0], [[0.01]]), (1.0, [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]]),
                   ([1e308, 0.0, 0.0], [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]])):
        cases.append(json.dumps({**report, "type": "BallReport",
                                 "body": {"t": 1.0, "sender": "tracker", "p_W": p, "v_W": [0.0, 0.0, 0.0],
                                          "cov_p": cov, "seq": 1}}).encode())
    cases += [_mutate(_base(a, b, rng), rng) for _ in range(N_RANDOM)]
    for k, payload in enumerate(cases):
        if rng.random() < 0.5 and payload.startswith(b"{"):
            # Most mutations keep a fresh, increasing sequence number, so that they reach the schema.
            try:
                e = json.loads(payload)
                if isinstance(e, dict) and isinstance(e.get("seq"), int):
                    e["seq"], e["ts"] = int(time.time() * 1e6) + k, time.time()
                    payload = json.dumps(e).encode()
            except (ValueError, RecursionError):
                pass
        a.sockets.send(frame(identity("tracker"), payload), b.address)
        sent += 1
        if k % 50 == 49 or k == len(cases) - 1:
            time.sleep(0.02)
            delivered += b.receive(5.0, "grabber")  # must not raise
    time.sleep(0.05)
    delivered += b.receive(5.0, "grabber")
    for m in delivered:
        _check_delivered(m)
        if isinstance(m, BallReport):
            perception.ingest_report(m, 5.0, stale_s=10.0)
        elif isinstance(m, PeerState):
            peers.ingest(m)
    if perception.world.initialised:
        assert np.isfinite(perception.world.estimate(5.0)[0]).all()
    for p in peers.predictions(5.0):
        assert np.isfinite(p.p_W).all()
    s = b.stats
    # Every datagram is accounted for: delivered or counted as rejected.
    assert s.delivered + s.rejected == sent, s
    assert s.rejected_malformed > sent // 3 and s.delivered > 0
