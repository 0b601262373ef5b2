"""Comms identities for tests: a key pair per name and the keyrings that list them."""

import time

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from mavlink_fakes import free_base_port

from aircatch.mission.comms_keys import Identity, Keyring, Sender, private_text, public_text
from aircatch.mission.udp_comms import UdpBus

KEYS = {n: Ed25519PrivateKey.generate() for n in ("grabber", "tracker", "operator", "mallory")}
ROLES = {"grabber": "grabber", "tracker": "tracker", "operator": "operator", "mallory": "tracker"}


def identity(name):
    return Identity(name, KEYS[name])


def keyring(*names, roles=None, hosts=None):
    """The keyring listing ``names``, each with its own role unless ``roles`` says otherwise."""
    roles, hosts = roles or {}, hosts or {}
    return Keyring([Sender(n, roles.get(n, ROLES[n]), KEYS[n].public_key(), *hosts.get(n, (None, None)))
                    for n in names])


def bus(name, *hears, port=0, peers=(), **kw):
    """A bus on loopback ``port`` (0: a free one) speaking as ``name`` and hearing ``hears``."""
    b = UdpBus(("127.0.0.1", port), list(peers), identity(name), keyring(*hears), **kw)
    b.register(name)
    return b


def free_ports(n):
    """``n`` consecutive free loopback ports."""
    p = free_base_port(n, offsets=(0,))
    return [("127.0.0.1", p + i) for i in range(n)]


def sender_config(name, role=None):
    """``comms.senders`` entry of ``name`` for a fly config."""
    return {"role": role or ROLES[name], "public_key": public_text(KEYS[name])}


def comms_config(name, bind, peers, hears):
    return {"bind": bind, "peers": list(peers), "key": private_text(KEYS[name]),
            "senders": {n: sender_config(n) for n in hears}}


def receive_until(b, name, n=1, timeout=2.0, t=0.0, pump=()):
    """Poll ``b`` until ``n`` messages arrived (or ``timeout`` wall s); ``pump`` buses are polled
    too, so that their handshake answers go out."""
    out, end = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        out += b.receive(t, name)
        for p in pump:
            p.receive(t, p.identity.name)
        time.sleep(0.005)
    return out
