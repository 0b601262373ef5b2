"""`aircatch loop-campaign`: seeded runs of a scenario flown by the onboard stack itself, in
processes, with an autopilot in the loop.

Each run draws its trial's conditions from its seed (the scenario's ``randomize`` section) and
writes that concrete scenario for every process to read; then ``aircatch sitl`` runs the world
with the chosen autopilot (``sim``: the fast emulator; ``ardupilot``: one ArduCopter SITL per UAV
flying the world through its JSON interface), and one ``aircatch fly`` per grabber and tracker,
each with its own comms key, talks MAVLink to its autopilot and signed UDP to the other.  The
world's referee judges: a run is a capture when the ball ends in a grabber's basket with no
collision.  It says how the mission does on the autopilot a team flies, against the simulated
one, with every process in real time (scaled by ``speedup``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import yaml

from aircatch.config.loader import with_changes
from aircatch.config.models import Role, Scenario
from aircatch.config.randomize import draw_trial
from aircatch.errors import AircatchError
from aircatch.experiments.ardupilot_sitl import ArdupilotOptions, serial0_url
from aircatch.experiments.campaign import wilson_interval
from aircatch.experiments.sitl import CAMERA_PORT_OFFSET
from aircatch.mission.comms_keys import write_key_pair

# Port offsets from the campaign's base port (UDP): UAV i's simulated autopilot on BASE + i, its
# camera feed on BASE + 100 + i (`aircatch sitl`'s numbering), its comms on BASE + 200 + i, and
# with ArduPilot in the loop its JSON physics link on BASE + 300 + i.
_COMMS_OFFSET = 200
_JSON_OFFSET = 300
# Wall seconds for `aircatch sitl` to open its ports before the agents connect.
_START_WALL_S = 3.0
# Mission seconds a runner has beyond the scenario's duration to land and report.
_LANDING_S = 60.0
# Wall seconds, beyond the mission's own limit, before a process that has not ended is killed.
_GRACE_WALL_S = 90.0
OPERATOR = "operator"


class LoopCampaignError(AircatchError):
    """A loop campaign could not be set up or a run's processes failed to report."""


@dataclass
class LoopRun:
    """One run: the world's verdict, and each agent's own word."""

    seed: int
    captured: bool
    collisions: int
    outcomes: dict[str, str]
    states: dict[str, list[str]]       # each agent's mission states, in order
    errors: dict[str, str]
    sim_duration_s: float
    wall_s: float


@dataclass
class LoopCampaign:
    scenario: str
    autopilot: str
    speedup: float
    runs: list[LoopRun]

    @property
    def captured(self) -> int:
        return sum(r.captured for r in self.runs)

    def summary(self) -> str:
        n = len(self.runs)
        lo, hi = wilson_interval(self.captured, n)
        coll = sum(r.collisions > 0 for r in self.runs)
        return (f"{self.scenario} with the {self.autopilot} autopilot in the loop: captured {self.captured}/{n} "
                f"({100 * lo:.0f}-{100 * hi:.0f} %), {coll} run(s) with a collision")

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "autopilot": self.autopilot, "speedup": self.speedup,
                "captured": self.captured, "runs": [asdict(r) for r in self.runs]}


def _flown(sc: Scenario) -> list[tuple[int, str, Role]]:
    return [(i, u.name, u.role) for i, u in enumerate(sc.uavs) if u.role in (Role.GRABBER, Role.TRACKER)]


def _fly_config(sc_path: Path, sc: Scenario, name: str, publics: dict[str, str], keys: Path, url: str,
                base: int, speedup: float, ardupilot: bool) -> dict:
    flown = _flown(sc)
    index = {n: i for i, n, _ in flown}
    roles = {n: r.value for _, n, r in flown}
    cfg = {
        "scenario": str(sc_path), "drone_detector": False, "time_scale": speedup,
        "max_duration_s": sc.sim.duration_s + _LANDING_S,
        "comms": {"bind": f"127.0.0.1:{base + _COMMS_OFFSET + index[name]}",
                  "peers": [f"127.0.0.1:{base + _COMMS_OFFSET + index[n]}" for n in index if n != name],
                  "key_file": str(keys / f"{name}.key"),
                  "senders": {**{n: {"role": roles[n], "public_key": publics[n]} for n in index if n != name},
                              OPERATOR: {"role": OPERATOR, "public_key": publics[OPERATOR]}}},
        "mavlink": {"url": url},
    }
    if ardupilot and roles[name] == Role.GRABBER.value:
        cfg["grab_switch"] = {"source": "rc_channel", "rc_channel": ArdupilotOptions.grab_rc_channel}
    return cfg


def _json_tail(text: str) -> dict | None:
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return None
    return None


def run_once(scenario: Scenario, seed: int, autopilot: str, speedup: float, workdir: Path, base_port: int,
             arducopter: Path | None = None, instance: int = 0) -> LoopRun:
    """One seeded run (see the module's text); ``workdir`` keeps its files and logs."""
    sc, _ = draw_trial(scenario, seed)
    sc = with_changes(sc, randomize=None, seed=seed)
    workdir.mkdir(parents=True, exist_ok=True)
    sc_path = workdir / "scenario.yaml"
    sc_path.write_text(yaml.safe_dump(sc.model_dump(mode="json")))
    keys = workdir / "keys"
    flown = _flown(sc)
    if not any(r == Role.GRABBER for _, _, r in flown):
        raise LoopCampaignError(f"{scenario.name}: no grabber to fly")
    publics = {n: write_key_pair(keys, n)[1] for n in [n for _, n, _ in flown] + [OPERATOR]}
    ardupilot = autopilot == "ardupilot"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    py = [sys.executable, "-m", "aircatch"]
    duration = sc.sim.duration_s + _LANDING_S
    sitl_cmd = py + ["sitl", str(sc_path), "--seed", str(seed), "--base-port", str(base_port),
                     "--speedup", f"{speedup:g}", "--duration", f"{duration:g}", "--json", "-v"]
    if ardupilot:
        sitl_cmd += ["--autopilot", "ardupilot", "--ardupilot-instance", str(instance),
                     "--ardupilot-json-port", str(base_port + _JSON_OFFSET),
                     "--ardupilot-dir", str(workdir / "ardupilot")]
        if arducopter is not None:
            sitl_cmd += ["--arducopter", str(arducopter)]
    else:
        sitl_cmd += ["--wait-clients"]
    logs = {n: open(workdir / f"{n}.log", "w") for n in ["sitl"] + [n for _, n, _ in flown]}
    wall0 = time.monotonic()
    procs: dict[str, subprocess.Popen] = {}
    out: dict[str, str] = {}
    try:
        procs["sitl"] = subprocess.Popen(sitl_cmd, stdout=subprocess.PIPE, stderr=logs["sitl"], text=True, env=env)
        time.sleep(_START_WALL_S)
        for k, (i, name, role) in enumerate(flown):
            url = serial0_url(instance + k) if ardupilot else f"udpout:127.0.0.1:{base_port + i}"
            cfg_path = workdir / f"{name}.yaml"
            cfg_path.write_text(yaml.safe_dump(_fly_config(sc_path, sc, name, publics, keys, url, base_port,
                                                           speedup, ardupilot)))
            procs[name] = subprocess.Popen(
                py + ["fly", "--role", role.value, "--uav", name, "--config", str(cfg_path),
                      "--camera", f"sitl:127.0.0.1:{base_port + CAMERA_PORT_OFFSET + i}", "--json", "-v"],
                stdout=subprocess.PIPE, stderr=logs[name], text=True, env=env)
        # The EKF's start (ArduPilot: about 40 s of simulated time) comes before the mission.
        limit = (duration + 60.0) / speedup + _GRACE_WALL_S
        for _, name, _ in flown:
            try:
                out[name] = procs[name].communicate(timeout=max(1.0, limit - (time.monotonic() - wall0)))[0]
            except subprocess.TimeoutExpired:
                procs[name].kill()
                out[name] = procs[name].communicate()[0]
        procs["sitl"].send_signal(signal.SIGINT)
        try:
            sim_text = procs["sitl"].communicate(timeout=60)[0]
        except subprocess.TimeoutExpired:
            procs["sitl"].kill()
            sim_text = procs["sitl"].communicate()[0]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        for f in logs.values():
            f.close()
    try:
        world = json.loads(sim_text)
    except json.JSONDecodeError:
        raise LoopCampaignError(f"seed {seed}: aircatch sitl did not report (see {workdir / 'sitl.log'})") from None
    (workdir / "world.json").write_text(sim_text)
    agents = {name: _json_tail(out.get(name, "")) or {} for _, name, _ in flown}
    collisions = sum(e["kind"] == "collision" for e in world["events"])
    return LoopRun(seed=seed, captured=any(world["ball_in_basket"].values()) and collisions == 0,
                   collisions=collisions,
                   outcomes={n: a.get("outcome", "no report") for n, a in agents.items()},
                   states={n: [s.split(":")[0] for _, s in a.get("mission_log", [])] for n, a in agents.items()},
                   errors={n: a["error"] for n, a in agents.items() if a.get("error")},
                   sim_duration_s=world["duration_s"], wall_s=time.monotonic() - wall0)


def loop_campaign(scenario: Scenario, runs: int, autopilot: str, speedup: float, out_dir: Path, base_port: int,
                  first_seed: int = 0, arducopter: Path | None = None, instance: int = 0,
                  progress=None) -> LoopCampaign:
    """``runs`` seeded runs, one after the other (each is several real-time processes)."""
    if autopilot not in ("sim", "ardupilot"):
        raise LoopCampaignError(f"autopilot must be sim or ardupilot, got {autopilot!r}")
    camp = LoopCampaign(scenario.name, autopilot, speedup, [])
    for seed in range(first_seed, first_seed + runs):
        r = run_once(scenario, seed, autopilot, speedup, out_dir / f"seed_{seed:04d}", base_port, arducopter,
                     instance)
        camp.runs.append(r)
        if progress is not None:
            progress(f"seed {seed}: {'captured' if r.captured else 'not captured'}; "
                     + ", ".join(f"{n} {o}" for n, o in r.outcomes.items())
                     + (f"; {r.collisions} collision(s)" if r.collisions else "")
                     + (f"; errors: {r.errors}" if r.errors else "") + f"  ({r.wall_s:.0f} s)")
    (out_dir / "loop_campaign.json").write_text(json.dumps(camp.to_dict(), indent=2))
    return camp
