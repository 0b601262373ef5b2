"""Happy paths of the flying commands run in-process: `aircatch sitl` (a short run, with a
ground-station --out address), `aircatch abort`."""

import contextlib
import json
import socket
import threading
import time

import yaml
from comms_fakes import KEYS, bus, comms_config
from mavlink_fakes import free_base_port

from aircatch.cli import main
from aircatch.mission.comms_keys import private_text
from aircatch.mission.udp_comms import OperatorAbort
from aircatch.vehicle import mavlink_messages as mm


def test_sitl_command_runs_and_reports(capsys):
    base = free_base_port(1)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.0)
    try:
        rc = main(["sitl", "static", "--base-port", str(base), "--duration", "1.5", "--speedup", "3",
                   "--camera", "none", "--out", f"127.0.0.1:{gcs.getsockname()[1]}", "--json"])
        out = capsys.readouterr()
        assert rc == 0
        d = json.loads(out.out)
        assert d["scenario"] == "static" and d["duration_s"] >= 1.49 and d["ball_attached"]
        assert f"mavlink udp 127.0.0.1:{base}" in out.err
        # The ground station's address got the heartbeats without asking.
        p = mm.parser()
        got = []
        while True:
            try:
                got += p.parse_buffer(gcs.recv(4096)) or []
            except BlockingIOError:
                break
        assert any(m.get_type() == "HEARTBEAT" and m.autopilot == mm.mav.MAV_AUTOPILOT_ARDUPILOTMEGA for m in got)
    finally:
        gcs.close()


@contextlib.contextmanager
def _listening_uav(port):
    """The grabber's bus hearing the operator, polled and acknowledging aborts as the onboard
    runner does, on a thread."""
    uav = bus("grabber", "operator", port=port)
    stop = threading.Event()

    def run():
        while not stop.is_set():
            uav.receive(0.0, "grabber")
            if uav.aborts:
                uav.acknowledge(0.0, "aborted")
            time.sleep(0.01)

    th = threading.Thread(target=run)
    th.start()
    try:
        yield uav
    finally:
        stop.set()
        th.join()
        uav.close()


def _operator_config(path, port, key_of="operator"):
    comms = comms_config("operator", "127.0.0.1:0", [f"127.0.0.1:{port}"], ["grabber"])
    comms["key"] = private_text(KEYS[key_of])
    path.write_text(yaml.safe_dump({"comms": comms}))
    return str(path)


def test_abort_command_reaches_the_uavs_and_reports_who_confirmed(tmp_path, capsys):
    port = free_base_port(1, offsets=(0,))
    with _listening_uav(port) as uav:
        cfg = _operator_config(tmp_path / "operator.yaml", port)
        assert main(["abort", "--config", cfg, "--reason", "bird strike", "--bind", "127.0.0.1:0"]) == 0
        assert "grabber: confirmed (aborted)" in capsys.readouterr().out
        assert uav.aborts and isinstance(uav.aborts[0], OperatorAbort) and uav.aborts[0].reason == "bird strike"
    assert main(["abort", "--reason", "x"]) == 2  # no peers, no key: one-line error


def test_abort_command_fails_visibly_when_a_uav_does_not_confirm(tmp_path, capsys):
    port = free_base_port(1, offsets=(0,))
    with _listening_uav(port) as uav:
        # Signed with a key the UAV does not list for the operator.
        cfg = _operator_config(tmp_path / "operator.yaml", port, key_of="mallory")
        assert main(["abort", "--config", cfg, "--bind", "127.0.0.1:0", "--timeout", "1"]) == 1
        out = capsys.readouterr()
        assert "grabber: NOT confirmed" in out.out and "NOT confirmed by grabber" in out.err
        assert uav.aborts == [] and uav.stats.rejected_forged > 0
    # Nobody listening at all.
    assert main(["abort", "--config", cfg, "--bind", "127.0.0.1:0", "--timeout", "0.5"]) == 1
