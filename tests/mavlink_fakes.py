"""A scripted autopilot on loopback UDP for the bridge's tests: answers heartbeats and commands,
streams the telemetry it is given, and records everything the bridge sends (decoded by pymavlink)."""

from __future__ import annotations

import contextlib
import socket
import threading
import time

from aircatch.vehicle import mavlink_messages as mm

mav = mm.mav


class FakeAutopilot:
    def __init__(self, sysid: int = 1, results: dict[int, int] | None = None, hb_hz: float = 10.0,
                 ack: bool = True, texts_after_ack: dict[int, bytes] | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.mav = mm.parser(sysid, 1)
        self.rx = mm.parser(255, 0)
        self.results = results or {}
        # A STATUSTEXT sent just after the COMMAND_ACK of these commands, as ArduPilot explains a refusal.
        self.texts_after_ack = texts_after_ack or {}
        # Parameters, answered with PARAM_VALUE; a name in ``params_fixed`` keeps its value when set.
        self.params: dict[str, float] = {"GUID_TIMEOUT": 3.0}
        self.params_fixed: set[str] = set()
        self.ack = ack
        self.hb_hz = hb_hz
        self.custom_mode = 0
        self.armed = False
        # ArduCopter's heartbeat says STANDBY while landed, ACTIVE in the air.
        self.system_status = mav.MAV_STATE_STANDBY
        self.client = None
        self.received: list[tuple[float, object]] = []
        self.stream: list = []  # callables returning a message, sent at hb_hz
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def send(self, msg) -> None:
        if self.client is not None:
            self.sock.sendto(msg.pack(self.mav), self.client)

    def heartbeat(self):
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                             self.custom_mode, self.system_status, 3)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
                self.client = addr
                for m in self.rx.parse_buffer(data) or []:
                    with self._lock:
                        self.received.append((time.monotonic(), m))
                    self._handle(m)
            except socket.timeout:
                pass
            now = time.monotonic()
            if now >= next_hb and self.client is not None:
                next_hb = now + 1.0 / self.hb_hz
                self.send(self.heartbeat())
                for f in self.stream:
                    self.send(f())

    def _param_value(self, name: str) -> None:
        keys = sorted(self.params)
        self.send(mav.MAVLink_param_value_message(name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32,
                                                  len(keys), keys.index(name)))

    def _handle(self, m) -> None:
        typ = m.get_type()
        if typ in ("PARAM_REQUEST_READ", "PARAM_SET"):
            name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id.decode().rstrip("\x00")
            if name in self.params:
                if typ == "PARAM_SET" and name not in self.params_fixed:
                    self.params[name] = float(m.param_value)
                self._param_value(name)
            return
        if typ != "COMMAND_LONG" or not self.ack:
            return
        res = self.results.get(m.command, mav.MAV_RESULT_ACCEPTED)
        if res == mav.MAV_RESULT_ACCEPTED:
            if m.command == mav.MAV_CMD_DO_SET_MODE:
                self.custom_mode = int(m.param2)
            elif m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = m.param1 > 0.5
        self.send(mav.MAVLink_command_ack_message(m.command, res, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
        if m.command in self.texts_after_ack:
            self.send(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_WARNING, self.texts_after_ack[m.command]))

    def messages(self, typ: str) -> list:
        with self._lock:
            return [m for _, m in self.received if m.get_type() == typ]

    def timed(self, typ: str) -> list[tuple[float, object]]:
        with self._lock:
            return [(t, m) for t, m in self.received if m.get_type() == typ]

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=1.0)
        self.sock.close()


def free_base_port(n: int = 1, lo: int = 20000, hi: int = 60000, offsets=(0, 100)) -> int:
    """A port p with p+o .. p+o+n-1 free on loopback for each offset o (MAVLink, camera feeds...)."""
    import random

    rng = random.Random()
    for _ in range(200):
        p = rng.randrange(lo, hi - 200)
        socks = []
        try:
            for q in [p + o + i for o in offsets for i in range(n)]:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", q))
            return p
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free ports")


@contextlib.contextmanager
def running_sitl(scenario, speedup: float, duration_s: float = 400.0):
    """``aircatch sitl`` in-process on a thread (no camera feeds): yields (server, MAVLink port)."""
    from aircatch.experiments.sitl import SitlServer
    from aircatch.vehicle.copter_endpoint import SitlOptions

    port = free_base_port(1)
    srv = SitlServer(scenario, SitlOptions(base_port=port, camera_mode="none", speedup=speedup))
    th = threading.Thread(target=srv.run, args=(duration_s,), daemon=True)
    th.start()
    try:
        yield srv, port
    finally:
        srv.stopped = True
        th.join(timeout=5)
        srv.close()
