"""Happy paths of the flying commands run in-process: `aircatch sitl` (a short run, with a
ground-station --out address), `aircatch abort`."""

import json
import socket
import time

import yaml
from mavlink_fakes import free_base_port

from aircatch.cli import main
from aircatch.mission.udp_comms import OperatorAbort, UdpBus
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


def test_abort_command_reaches_the_uavs(tmp_path, capsys):
    key = "abort-test-secret-key"
    uav = UdpBus(("127.0.0.1", 0), [], key.encode())
    uav.register("grabber")
    try:
        cfg = tmp_path / "fly.yaml"
        cfg.write_text(yaml.safe_dump({"comms": {"key": key, "peers": [f"127.0.0.1:{uav.address[1]}"]}}))
        assert main(["abort", "--config", str(cfg), "--reason", "bird strike", "--bind", "127.0.0.1:0"]) == 0
        assert "abort sent to 1 peer" in capsys.readouterr().out
        end = time.monotonic() + 2.0
        while not uav.aborts and time.monotonic() < end:
            uav.receive(0.0, "grabber")
            time.sleep(0.01)
        assert uav.aborts and isinstance(uav.aborts[0], OperatorAbort) and uav.aborts[0].reason == "bird strike"
        assert main(["abort", "--reason", "x"]) == 2  # no peers, no key: one-line error
    finally:
        uav.close()
