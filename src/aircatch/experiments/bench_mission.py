"""`aircatch bench mission`: real-time factor of whole model-mode missions.

Flies seeded missions of a scenario one after another in this process, as a campaign worker does
(fast camera model, no video, no outputs), and reports for each the simulated time, the wall and
CPU time it took (building the world included: a campaign pays it per trial) and their ratios,
plus the time the process took to import the mission code before the first one.  On a shared
machine the CPU-time figure is the steadier one (it leaves out the time the process waits for a
core).
"""

from __future__ import annotations

import time

import numpy as np


def bench_mission(scenario: str = "static", seeds: list[int] | None = None) -> dict:
    """Real-time factors of the missions of ``scenario`` (a packaged name or a file) with
    ``seeds`` (0, 1, 2 by default), camera model.

    Returns
    -------
    dict with ``import_s`` (wall time to import the mission code, when this call is the first
    to import it, else about 0), ``missions`` (per seed: ``sim_s``, ``wall_s``, ``cpu_s``,
    ``rtf``, ``rtf_cpu``, ``cause``) and the medians ``rtf_median`` and ``rtf_cpu_median``.
    """
    t0 = time.perf_counter()
    from aircatch.config import load_scenario
    from aircatch.experiments.mission_run import CameraMode, run_mission

    import_s = time.perf_counter() - t0
    sc = load_scenario(scenario)
    missions = []
    for seed in ([0, 1, 2] if seeds is None else seeds):
        w0, c0 = time.perf_counter(), time.process_time()
        r = run_mission(sc, seed=seed, camera=CameraMode.MODEL)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        missions.append({"seed": seed, "sim_s": r.duration_s, "wall_s": wall, "cpu_s": cpu,
                         "rtf": r.duration_s / wall, "rtf_cpu": r.duration_s / cpu, "cause": r.cause})
    return {"scenario": sc.name, "camera": CameraMode.MODEL.value, "import_s": import_s,
            "missions": missions,
            "rtf_median": float(np.median([m["rtf"] for m in missions])),
            "rtf_cpu_median": float(np.median([m["rtf_cpu"] for m in missions]))}
