"""A flood on the comms port: the real peer's messages keep arriving, and a poll stays bounded."""

import subprocess
import sys
import time

import numpy as np
from comms_fakes import bus, free_ports

from aircatch.messages import PeerState
from aircatch.mission.comms_sockets import OPEN_DRAIN_BUDGET, PEER_DRAIN_BUDGET
from aircatch.mission.udp_comms import OPEN_VERIFY_BUDGET

FLOOD_S = 1.5
# Junk as fast as one process sends it: garbage, and datagrams framed as the tracker's (its name
# in the clear, a signature that does not check), from a port the tracker does not send from.
FLOODER = """
import os, socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
target = ("127.0.0.1", int(sys.argv[1]))
junk = [os.urandom(64), b"ACM2" + bytes([7]) + b"tracker" + os.urandom(64) + b'{"type":"PeerState"}']
end, n = time.monotonic() + float(sys.argv[2]), 0
while time.monotonic() < end:
    for _ in range(100):
        try:
            s.sendto(junk[n % 2], target)
        except OSError:
            pass
        n += 1
print(n)
"""


def test_the_peers_messages_keep_arriving_under_a_flood():
    ta, ga = free_ports(2)
    a = bus("tracker", "grabber", port=ta[1], peers=[ga], max_rate_hz=100.0)
    b = bus("grabber", "tracker", port=ga[1], peers=[ta], max_rate_hz=100.0)
    flooder = None
    try:
        for _ in range(20):  # the handshake, before the flood
            a.send(0.0, "tracker", PeerState(0.0, "tracker", np.zeros(3), np.zeros(3), False, 1))
            b.receive(0.0, "grabber")
            a.receive(0.0, "tracker")
            time.sleep(0.01)
        flooder = subprocess.Popen([sys.executable, "-c", FLOODER, str(ga[1]), str(FLOOD_S)], stdout=subprocess.PIPE,
                                   text=True)
        time.sleep(0.2)  # the flood under way
        sent = got = polls = 0
        t = 1.0
        while flooder.poll() is None:
            t += 0.02
            sent += a.send(t, "tracker", PeerState(t, "tracker", np.zeros(3), np.zeros(3), False, 1))
            a.receive(t, "tracker")
            got += sum(isinstance(m, PeerState) for m in b.receive(t, "grabber"))
            polls += 1
            time.sleep(0.02)
        n_junk = int(flooder.communicate(timeout=10)[0])
        got += sum(isinstance(m, PeerState) for m in b.receive(t, "grabber"))
        polls += 1
    finally:
        if flooder is not None and flooder.poll() is None:
            flooder.kill()
            flooder.wait()
        a.close()
        b.close()
    s = b.stats
    junk_read = s.rejected_malformed + s.dropped_flood + s.rejected_forged
    assert n_junk > 10_000 and sent > 10
    # Each poll read at most its budgets, and the peer's messages came through (on one shared
    # socket none did: the kernel dropped them with the junk it had no room for).
    assert junk_read <= polls * (OPEN_DRAIN_BUDGET + PEER_DRAIN_BUDGET)
    # The junk framed as the tracker's was rate-limited before its signature was checked, and the
    # checks it got were within the open socket's budget.
    assert s.dropped_flood > 0 and s.rejected_forged <= polls * OPEN_VERIFY_BUDGET
    assert got >= 0.9 * sent, f"{got} of {sent} peer messages, {junk_read} of {n_junk} junk datagrams read"
