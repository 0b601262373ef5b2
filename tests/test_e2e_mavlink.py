"""End to end: the collaborative scenario flown by two agent processes (``aircatch fly``), each
talking MAVLink to ``aircatch sitl`` and authenticated UDP to the other, all on loopback."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml
from comms_fakes import comms_config
from mavlink_fakes import free_base_port

SPEEDUP = 2.0


def _fixed_collaborative(path):
    """The collaborative scenario at its nominal geometry and with exact own-state reports: this
    test is of the MAVLink and UDP plumbing on a known situation.  Two processes in real time
    make every run a different draw of timing; with the gnss errors on top the mission (not the
    plumbing) fails often enough that the test would say nothing about the link."""
    from aircatch.config import load_scenario

    data = load_scenario("collaborative").model_copy(update={"randomize": None}).model_dump(mode="json")
    for u in data["uavs"]:
        u["sensors"]["estimator"] = {"preset": "ideal"}
    path.write_text(yaml.safe_dump(data))
    return path


def _fly_config(path, name, mav_port, bind, peer, scenario):
    other = "tracker" if name == "grabber" else "grabber"
    path.write_text(yaml.safe_dump({
        "scenario": str(scenario),
        "comms": comms_config(name, f"127.0.0.1:{bind}", [f"127.0.0.1:{peer}"], [other, "operator"]),
        "drone_detector": False, "time_scale": SPEEDUP, "max_duration_s": 175.0,
        # Mission seconds, which run twice as fast as the wall clock here: on a shared machine a
        # frame or a guidance step may come a few hundred milliseconds late.
        "mavlink": {"url": f"udpout:127.0.0.1:{mav_port}", "watchdog_timeout_s": 1.0},
        "safety": {"camera_timeout_s": 2.0}}))


def _json_line(text):
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError(f"no JSON result in:\n{text[-2000:]}")


@pytest.mark.slow
def test_collaborative_capture_with_agent_processes(tmp_path):
    base = free_base_port(2, offsets=(0, 100, 200))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    py = [sys.executable, "-m", "aircatch"]
    scenario = _fixed_collaborative(tmp_path / "collaborative.yaml")
    _fly_config(tmp_path / "grabber.yaml", "grabber", base, base + 200, base + 201, scenario)  # scenario UAV 0
    _fly_config(tmp_path / "tracker.yaml", "tracker", base + 1, base + 201, base + 200, scenario)  # scenario UAV 1
    logs = {n: open(tmp_path / f"{n}.log", "w") for n in ("sitl", "grabber", "tracker")}
    sitl = subprocess.Popen(py + ["sitl", str(scenario), "--base-port", str(base), "--speedup", str(SPEEDUP),
                                  "--wait-clients", "--duration", "195", "--json", "-v"],
                            stdout=subprocess.PIPE, stderr=logs["sitl"], text=True, env=env)
    agents = {}
    try:
        time.sleep(1.0)
        for role, i in (("tracker", 1), ("grabber", 0)):
            agents[role] = subprocess.Popen(
                py + ["fly", "--role", role, "--config", str(tmp_path / f"{role}.yaml"),
                      "--camera", f"sitl:127.0.0.1:{base + 100 + i}", "--json", "-v"],
                stdout=subprocess.PIPE, stderr=logs[role], text=True, env=env)
        out = {}
        for role, p in agents.items():
            out[role] = p.communicate(timeout=200)[0]
        sitl.send_signal(signal.SIGINT)
        sim = json.loads(sitl.communicate(timeout=30)[0])
    finally:
        for p in [*agents.values(), sitl]:
            if p.poll() is None:
                p.kill()
                p.wait()
        for f in logs.values():
            f.close()
    grabber, tracker = _json_line(out["grabber"]), _json_line(out["tracker"])
    log_hint = (tmp_path / "grabber.log").read_text()[-3000:]
    states = {n: [s.split(":")[0] for _, s in r["mission_log"]] for n, r in (("grabber", grabber), ("tracker", tracker))}
    # The link, the take-offs and the commands went over MAVLink to the simulated autopilots.
    for name in ("grabber", "tracker"):
        rx = sim["received"][name]
        assert rx.get("HEARTBEAT", 0) > 10 and rx.get("COMMAND_LONG", 0) >= 3
        assert rx.get("SET_POSITION_TARGET_LOCAL_NED", 0) > 100, rx
        assert "takeoff" in states[name], states[name]
    assert states["grabber"][-1] in ("done", "failed"), states["grabber"]
    assert grabber["commands"].get("SET_POSITION_TARGET_LOCAL_NED", 0) > 100
    assert grabber["commands"].get("COMMAND_LONG", 0) >= 4  # GUIDED, arm, take-off, servo, LAND
    # Tracking: the tracker kept the ball in view and reported it over the network; the grabber
    # waited for the report, then tracked the ball and lined its basket up with it.
    assert "track_ball" in states["tracker"]
    assert states["grabber"][0] == "wait_for_report" and "track_ball" in states["grabber"]
    assert "align" in states["grabber"], log_hint
    assert tracker["comms"]["sent"] > 20 and grabber["comms"]["delivered"] > 20
    for r in (grabber, tracker):
        assert r["comms"]["rejected_forged"] == 0 and r["comms"]["rejected_replayed"] == 0
        assert r["comms"]["rejected_malformed"] == 0 and r["comms"]["send_invalid"] == 0
    # The outcome: two processes in real time make each run its own draw of timing, and the
    # run-in is a knife edge in these conditions (about one run in three misses here, and a miss
    # can end with the freed rod striking the grabber: see docs/reproduction.md).  Either way the
    # grabber's word and the simulated world agree.
    if grabber["outcome"] == "captured":
        assert not any(e["kind"] == "collision" for e in sim["events"])
        assert grabber["ok"] and grabber["mission_state"] == "done", log_hint
        assert sim["ball_in_basket"]["grabber"] and not sim["ball_attached"]
        assert tracker["ok"] and "land" in states["tracker"] and states["tracker"][-1] == "done"
        assert any(e["kind"] == "grab_switch_closed" for e in sim["events"])
    else:
        assert grabber["mission_state"] == "failed" and not sim["ball_in_basket"]["grabber"], log_hint
