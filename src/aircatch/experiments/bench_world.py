"""`aircatch bench world`: real-time factor of the simulated world.

Two figures on one core: physics and control of three UAVs (plus the target drone) headless, and
the same with three 640x480 cameras rendering at 30 Hz.  The UAVs fly a velocity pattern so the
controllers and wind work as in a mission.  Each figure comes as wall time and as this process's
CPU time: on a shared machine the second is the steadier one (it leaves out the time the
process waits for a core).
"""

from __future__ import annotations

import math
import time

import numpy as np

from aircatch.config import load_scenario
from aircatch.config.loader import with_changes
from aircatch.config.models import Role, Scenario
from aircatch.experiments.simulation import Simulation
from aircatch.messages import BodyVelocityCommand


def bench_scenario() -> Scenario:
    """The collaborative scenario with a third UAV, the tracker's airframe without a camera (idle:
    a tracker without one is no valid scenario's): three UAVs, three cameras."""
    sc = load_scenario("collaborative")
    tracker = next(u for u in sc.uavs if u.role == Role.TRACKER)
    extra = with_changes(tracker, name="tracker2", role=Role.IDLE, start_m=(-12.0, 0.0, 0.0), cameras=())
    return with_changes(sc, uavs=(*sc.uavs, extra))


def _fly(sim: Simulation, seconds: float, render=None) -> tuple[float, float]:
    """Wall and CPU time (s) to simulate ``seconds`` with the UAVs circling slowly."""
    period = 1.0 / sim.scenario.sim.camera_rate_hz
    next_frame = sim.t
    t0, c0 = time.perf_counter(), time.process_time()
    n = int(round(seconds / sim.dt))
    for k in range(n):
        if k % 5 == 0:
            for i, v in enumerate(sim.vehicles.values()):
                phase = 0.2 * sim.t + i
                v.send_body_velocity(BodyVelocityCommand(
                    sim.t, np.array([2.0 * math.cos(phase), 2.0 * math.sin(phase), 0.0]), 0.1))
        sim.step()
        if render is not None and sim.t >= next_frame:
            next_frame += period
            render()
    return time.perf_counter() - t0, time.process_time() - c0


def bench_world(seconds: float = 120.0, render_seconds: float = 10.0, block_seconds: float = 5.0) -> dict:
    """Real-time factors of physics + control alone and with three cameras rendering.

    Each figure is the median over blocks of ``block_seconds`` of simulated time, with the
    slowest and fastest block beside it: at 100x real time a block is 50 ms of wall time, and on
    a shared machine a single long timing mixes in whatever else ran meanwhile.
    """
    sc = bench_scenario()
    sim = Simulation(sc)
    for v in sim.vehicles.values():
        v.arm_and_takeoff(v.cfg.hold_altitude_m)
    sim.run_for(6.0)
    wall, cpu = _blocks(sim, seconds, block_seconds)
    out = {"uavs": len(sc.uavs), "physics_rate_hz": sc.sim.physics_rate_hz,
           "control_rate_hz": sc.sim.control_rate_hz, "blocks": len(wall), "block_s": block_seconds,
           **_factors("physics_control", wall, cpu, block_seconds),
           "physics_control_us_per_sim_s": float(np.median(wall)) / block_seconds * 1e6}
    from aircatch.world.cameras import CameraRig

    rig = CameraRig(sim.world)
    names = rig.names
    rig.render(names[0])
    wall, cpu = _blocks(sim, render_seconds, block_seconds,
                        render=lambda: [rig.render(n) for n in names])
    out.update({"cameras": len(names), "camera_rate_hz": sc.sim.camera_rate_hz,
                "resolution": "640x480", **_factors("with_cameras", wall, cpu, block_seconds),
                "render_ms_per_frame": _render_ms(rig, names)})
    rig.close()
    return out


def _blocks(sim: Simulation, seconds: float, block_seconds: float, render=None) -> tuple[list, list]:
    """Wall and CPU times of consecutive blocks covering ``seconds`` (at least one block)."""
    if not (block_seconds > 0 and seconds > 0):
        raise ValueError(f"seconds and block_seconds must be positive, got {seconds} and {block_seconds}")
    n = max(1, int(round(seconds / block_seconds)))
    times = [_fly(sim, block_seconds, render) for _ in range(n)]
    return [w for w, _ in times], [c for _, c in times]


def _factors(name: str, wall: list, cpu: list, block_seconds: float) -> dict:
    """``{name}_rtf`` (median block by wall time), ``_rtf_range`` (slowest, fastest block) and
    ``_rtf_cpu`` (median block by CPU time)."""
    return {f"{name}_rtf": block_seconds / float(np.median(wall)),
            f"{name}_rtf_range": [block_seconds / max(wall), block_seconds / min(wall)],
            f"{name}_rtf_cpu": block_seconds / float(np.median(cpu))}


def _render_ms(rig, names, n: int = 30) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        rig.render(names[0])
    return (time.perf_counter() - t0) / n * 1e3
