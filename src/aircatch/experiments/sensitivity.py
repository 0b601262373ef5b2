"""`aircatch sensitivity`: success against one condition at a time, so that a team can read off
how good its EKF and its camera must be, and how much wind the capture takes.

Each row sets one condition on every UAV of the scenario (the rest as the scenario has them,
its randomised ranges included) and flies a campaign of the same seeds per value: velocity error
(the estimator's velocity sigma), attitude error (tilt and heading sigma), camera latency, and
mean wind (the drawn wind speed pinned to the value, turbulence scaled to it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from aircatch.config.loader import with_changes
from aircatch.config.models import Scenario
from aircatch.experiments.campaign import CampaignSummary, run_campaign, save_campaign
from aircatch.experiments.trial_pool import RayBackend
from aircatch.experiments.mission_run import CameraMode


def _estimator(sc: Scenario, **override: float) -> Scenario:
    uavs = []
    for u in sc.uavs:
        est = with_changes(u.sensors.estimator, **override)
        est.resolve()  # an override no process could have fails here, before any trial
        uavs.append(with_changes(u, sensors=with_changes(u.sensors, estimator=est)))
    return with_changes(sc, uavs=tuple(uavs))


def _latency(sc: Scenario, latency_s: float) -> Scenario:
    uavs = tuple(with_changes(u, cameras=tuple(with_changes(c, latency_s=latency_s) for c in u.cameras))
                 for u in sc.uavs)
    return with_changes(sc, uavs=uavs)


def _wind(sc: Scenario, speed: float) -> Scenario:
    wind = with_changes(sc.wind, mean_speed_mps=speed,
                        turbulence=with_changes(sc.wind.turbulence, w20_mps=speed))
    r = sc.randomize
    if r is not None:
        r = with_changes(r, wind=with_changes(r.wind, speed_mps=(speed, speed)))
    return with_changes(sc, wind=wind, randomize=r)


@dataclass(frozen=True)
class Row:
    """One condition swept over its values."""

    name: str
    unit: str
    values: tuple[float, ...]
    apply: Callable[[Scenario, float], Scenario]


#: The issue's grid: velocity error 0-0.2 m/s, attitude error 0-2 deg, latency 0-200 ms, wind 0-9 m/s.
ROWS = (
    Row("velocity error", "m/s", (0.0, 0.05, 0.1, 0.2), lambda sc, v: _estimator(sc, velocity_sigma_mps=v)),
    Row("attitude error", "deg", (0.0, 0.5, 1.0, 2.0),
        lambda sc, v: _estimator(sc, roll_pitch_sigma_deg=v, yaw_sigma_deg=v)),
    Row("camera latency", "ms", (0.0, 60.0, 120.0, 200.0), lambda sc, v: _latency(sc, v / 1000.0)),
    Row("mean wind", "m/s", (0.0, 3.0, 6.0, 9.0), _wind),
)


@dataclass
class Sensitivity:
    scenario: str
    trials: int
    cells: dict[str, list[tuple[float, CampaignSummary]]]

    def markdown(self) -> str:
        rows = ROWS_BY_NAME
        lines = [f"Sensitivity of `{self.scenario}` ({self.trials} model-mode trials per cell, the same seeds in "
                 "every cell; success with its Wilson 95 % interval):", ""]
        for name, cells in self.cells.items():
            unit = rows[name].unit
            lines += [f"| {name} ({unit}) | " + " | ".join(f"{v:g}" for v, _ in cells) + " |",
                      "| --- |" + " --- |" * len(cells),
                      "| success | " + " | ".join(
                          f"{c.successes}/{c.trials} ({100 * c.wilson95[0]:.0f}-{100 * c.wilson95[1]:.0f}%)"
                          for _, c in cells) + " |", ""]
        return "\n".join(lines)


ROWS_BY_NAME = {r.name: r for r in ROWS}


def sensitivity(scenario: Scenario, trials: int, workers: int = 1, out: Path | None = None,
                rows: tuple[str, ...] | None = None, progress: bool = True,
                ray: RayBackend | None = None) -> Sensitivity:
    """Fly ``trials`` seeds per value of each row (all rows unless ``rows`` names some), in
    ``workers`` processes or on Ray."""
    chosen = [ROWS_BY_NAME[n] for n in rows] if rows else list(ROWS)
    cells: dict[str, list[tuple[float, CampaignSummary]]] = {}
    for row in chosen:
        cells[row.name] = []
        for v in row.values:
            sc = row.apply(scenario, v)
            c = run_campaign(sc, trials, workers, CameraMode.MODEL, progress=progress, ray=ray)
            cells[row.name].append((v, c))
            if out is not None:
                save_campaign(c, out / f"{row.name.replace(' ', '_')}-{v:g}")
    result = Sensitivity(scenario.name, trials, cells)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "sensitivity.md").write_text(result.markdown() + "\n")
    return result
