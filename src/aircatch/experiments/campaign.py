"""`aircatch campaign`: N seeded missions in parallel processes (or on Ray), summarised as a table."""

from __future__ import annotations

import json
import math
import os
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from aircatch.config.models import Scenario
from aircatch.experiments.mission_run import CameraMode, run_mission
from aircatch.experiments.referee import Cause
from aircatch.experiments.trial_pool import RayBackend, run_trials


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class CampaignSummary:
    scenario: str
    camera: str
    trials: int
    successes: int
    success_rate: float
    wilson95: tuple[float, float]
    median_capture_s: float | None
    p90_capture_s: float | None
    causes: dict[str, int]
    collisions: int
    # Runs ended by two of our UAVs closer than the referee's minimum separation.
    separations: int
    min_clearance_m: float
    # Closest two of our airborne UAVs came over all runs (m); None where no run had two aloft.
    min_separation_m: float | None
    wall_s: float
    runs: list[dict] = field(default_factory=list, repr=False)

    def table(self) -> str:
        lo, hi = self.wilson95
        med = "-" if self.median_capture_s is None else f"{self.median_capture_s:.1f} s"
        p90 = "-" if self.p90_capture_s is None else f"{self.p90_capture_s:.1f} s"
        lines = ["| scenario | camera | trials | success | 95% CI (Wilson) | median capture | p90 capture | "
                 "collisions | separation failures |",
                 "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
                 f"| {self.scenario} | {self.camera} | {self.trials} | {self.successes}/{self.trials} "
                 f"({100 * self.success_rate:.1f}%) | {100 * lo:.1f}-{100 * hi:.1f}% | {med} | {p90} | "
                 f"{self.collisions} | {self.separations} |",
                 "", "| cause | count |", "| --- | --- |"]
        lines += [f"| {c} | {n} |" for c, n in sorted(self.causes.items(), key=lambda kv: -kv[1])]
        failed = [r for r in self.runs if not r["captured"]]
        if failed:
            lines += ["", f"Failed trials (replay one with `aircatch run {self.scenario} --seed N "
                          f"--camera {self.camera}`):", "", "| seed | cause | drawn conditions |", "| --- | --- | --- |"]
            for r in failed:
                cond = r.get("conditions")
                drawn = "-" if not cond else ", ".join(f"{k} {v}" for k, v in cond.items())
                lines.append(f"| {r['seed']} | {r['cause']} | {drawn} |")
        return "\n".join(lines)


def _one(args: tuple[Scenario, int, str]) -> dict:
    scenario, seed, camera = args
    r = run_mission(scenario, seed=seed, camera=CameraMode(camera))
    d = r.to_dict()
    d.pop("events")
    d.pop("mission_log")
    return d


def run_campaign(scenario: Scenario, trials: int, workers: int = 1, camera: CameraMode = CameraMode.MODEL,
                 first_seed: int = 0, progress: bool = False, ray: RayBackend | None = None) -> CampaignSummary:
    """Fly ``trials`` missions with seeds first_seed.. in ``workers`` processes (or on Ray)."""
    import time

    from tqdm import tqdm

    t0 = time.perf_counter()
    jobs = [(scenario, first_seed + k, camera.value) for k in range(trials)]
    bar = tqdm(total=trials, unit="run", desc=f"{scenario.name} ({camera.value})", leave=False,
               disable=not (progress and sys.stderr.isatty()))
    runs: list[dict] = []

    def record(d: dict) -> None:
        runs.append(d)
        bar.update(1)

    run_trials(_one, jobs, workers, record, ray)
    bar.close()
    runs.sort(key=lambda r: r["seed"])
    return summarise(scenario.name, camera.value, runs, time.perf_counter() - t0)


def summarise(scenario: str, camera: str, runs: list[dict], wall_s: float) -> CampaignSummary:
    """The summary of a campaign's runs (each a run's summary dict, as :func:`_one` gives)."""
    trials = len(runs)
    ok = [r for r in runs if r["captured"]]
    times = np.array([r["capture_time_s"] for r in ok]) if ok else np.array([])
    causes = Counter(r["cause"] for r in runs if not r["captured"])
    return CampaignSummary(
        scenario=scenario, camera=camera, trials=trials, successes=len(ok),
        success_rate=len(ok) / trials if trials else 0.0, wilson95=wilson_interval(len(ok), trials),
        median_capture_s=float(np.median(times)) if len(times) else None,
        p90_capture_s=float(np.percentile(times, 90)) if len(times) else None,
        causes=dict(causes), collisions=causes[Cause.COLLISION.value],
        separations=causes[Cause.SEPARATION.value],
        # A sweep's crashed trial has no clearance (None): it measured nothing.
        min_clearance_m=min((r["min_clearance_m"] for r in runs if r["min_clearance_m"] is not None),
                            default=math.inf),
        min_separation_m=min((r["min_separation_m"] for r in runs if r["min_separation_m"] is not None),
                             default=None),
        wall_s=wall_s, runs=runs)


def save_campaign(summary: CampaignSummary, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.json").write_text(json.dumps(asdict(summary), indent=2))
    (out / "campaign.md").write_text(summary.table() + "\n")


def default_workers() -> int:
    return max(1, (os.cpu_count() or 1))
