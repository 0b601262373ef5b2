"""`aircatch reproduce`: the paper's three experiments as campaigns, beside the paper's results,
plus the ablation that shows what the tracker UAV is worth."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from aircatch.config import load_scenario
from aircatch.config.loader import with_changes
from aircatch.config.models import Role, Scenario
from aircatch.experiments.campaign import CampaignSummary, run_campaign, save_campaign
from aircatch.experiments.mission_run import CameraMode

# Successes out of 10 trials in the paper (section 4), on hardware.
PAPER = {"static": (8, 10), "moving": (7, 10), "collaborative": (9, 10)}


def without_tracker(sc: Scenario) -> Scenario:
    """The same scenario with the tracker UAV left on the ground (idle)."""
    uavs = tuple(with_changes(u, role=Role.IDLE) if u.role == Role.TRACKER else u for u in sc.uavs)
    return with_changes(sc, uavs=uavs, name=f"{sc.name}-no-tracker")


@dataclass
class Reproduction:
    model: dict[str, CampaignSummary]
    render: dict[str, CampaignSummary]
    ablation: CampaignSummary | None
    with_tracker: CampaignSummary | None = None

    def markdown(self) -> str:
        rows = ["| experiment | paper (hardware) | aircatch, model cameras | 95% CI | median capture | "
                "aircatch, rendered cameras | collisions | separation failures |",
                "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for name, (k, n) in PAPER.items():
            m, r = self.model.get(name), self.render.get(name)
            if m is None:
                continue
            lo, hi = m.wilson95
            med = "-" if m.median_capture_s is None else f"{m.median_capture_s:.1f} s"
            rr = "-" if r is None else f"{r.successes}/{r.trials}"
            coll = m.collisions + (r.collisions if r else 0)
            sep = m.separations + (r.separations if r else 0)
            rows.append(f"| {name} | {k}/{n} | {m.successes}/{m.trials} ({100 * m.success_rate:.1f}%) | "
                        f"{100 * lo:.1f}-{100 * hi:.1f}% | {med} | {rr} | {coll} | {sep} |")
        out = "\n".join(rows)
        if self.ablation is not None and self.with_tracker is not None:
            a, c = self.ablation, self.with_tracker
            out += (f"\n\nWhat the tracker is worth (collaborative_far: the target 50 m away, out of "
                    f"the grabber's camera range). Grabber alone: "
                    f"{a.successes}/{a.trials} ({100 * a.success_rate:.1f}%), {_median(a)}; with the "
                    f"tracker: {c.successes}/{c.trials} ({100 * c.success_rate:.1f}%), {_median(c)}.")
        return out + "\n"


def _median(c: CampaignSummary) -> str:
    return "no capture" if c.median_capture_s is None else f"median capture {c.median_capture_s:.1f} s"


def reproduce(trials: int = 200, render_trials: int = 10, workers: int = 1, out: Path = Path("runs/reproduce"),
              progress: bool = True, ablation_trials: int | None = None) -> Reproduction:
    """Run the experiments; ``ablation_trials`` (default: ``trials``) sizes the two
    collaborative_far campaigns, whose missions last longest."""
    n_far = trials if ablation_trials is None else ablation_trials
    model, render = {}, {}
    for name in PAPER:
        sc = load_scenario(name)
        model[name] = run_campaign(sc, trials, workers, CameraMode.MODEL, progress=progress)
        save_campaign(model[name], out / f"{name}-model")
        if render_trials:
            render[name] = run_campaign(sc, render_trials, workers, CameraMode.RENDER, first_seed=10_000,
                                        progress=progress)
            save_campaign(render[name], out / f"{name}-render")
    # What the tracker is worth: the target 50 m away, out of the grabber's camera range.
    far = load_scenario("collaborative_far")
    with_t = run_campaign(far, n_far, workers, CameraMode.MODEL, progress=progress)
    save_campaign(with_t, out / "collaborative_far-model")
    ablation = run_campaign(without_tracker(far), n_far, workers, CameraMode.MODEL, progress=progress)
    save_campaign(ablation, out / "collaborative_far-no-tracker-model")
    rep = Reproduction(model, render, ablation, with_t)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.md").write_text(rep.markdown())
    return rep
