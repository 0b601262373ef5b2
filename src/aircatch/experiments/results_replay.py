"""Replaying failed trials for the results page.

Each replay writes the folder `aircatch run` writes (summary.json, trajectory.png, range.png,
run.mcap, and mission.mp4 when its video is asked for), in a pool of worker processes as
campaign.py flies its trials.  A trial is the same run every time (DESIGN.md: same scenario and
seed, same run), so a folder that already holds the trial's summary is kept: a second report
flies only what is new, such as the videos a larger ``--videos`` asks for.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import shlex
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import yaml

from aircatch.config import available_scenarios, load_scenario
from aircatch.config.models import Scenario
from aircatch.experiments.mission_run import CameraMode
from aircatch.experiments.results_data import Trial

SUMMARY = "summary.json"
VIDEO = "mission.mp4"
PLOTS = ("trajectory.png", "range.png")
LOG = "run.mcap"

# Two flights of one trial end at the same physics step: closer than a step (2 ms at 500 Hz)
# is the same end, further is another run.
SAME_END_TOL_S = 1e-6


@dataclass(frozen=True)
class Replay:
    """One failed trial's replay: the scenario `aircatch run` loads (a packaged name or a
    file), the seed and camera, the folder it writes, and whether it renders the video."""

    scenario: str
    seed: int
    camera: str
    out: Path
    video: bool

    def command(self, with_out: bool = False) -> str:
        """The `aircatch run` command line of this trial; ``with_out``: writing this folder, video included."""
        cmd = f"aircatch run {shlex.quote(self.scenario)} --seed {self.seed} --camera {self.camera}"
        return cmd + f" --out {shlex.quote(str(self.out))}" if with_out else cmd


def resolve_scenario(name: str, files: dict[str, str]) -> str | None:
    """What `aircatch run` loads for the scenario named ``name``: the file given for that name,
    else the packaged scenario of that name, else None (the trial cannot be replayed)."""
    if name in files:
        return files[name]
    return name if name in available_scenarios() else None


def scenario_files(paths: list[str]) -> dict[str, str]:
    """The scenario files given on the command line, by the name each one declares."""
    return {load_scenario(p).name: p for p in paths}


def write_point_files(scenarios: list[Scenario], folder: Path) -> list[Path]:
    """Each sweep point's scenario as a YAML file `aircatch run` loads (the sweep's table keeps
    the points' values, not their scenarios)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, sc in enumerate(scenarios):
        path = folder / f"point-{i}.yaml"
        path.write_text(yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False))
        paths.append(path)
    return paths


def choose(failed: list[Trial], n: int) -> list[Trial]:
    """Up to ``n`` of the failed trials, taking their kinds in turn, so that a few replays show
    every kind of failure: a kind is a cause (at one sweep point), the commonest first, and each
    kind's trials go in seed order."""
    kinds: dict[tuple, list[Trial]] = defaultdict(list)
    for t in failed:
        kinds[(t.point if t.point is not None else -1, t.record["cause"])].append(t)
    order = sorted(kinds, key=lambda k: (-len(kinds[k]), k))
    chosen: list[Trial] = []
    depth = 0
    while len(chosen) < min(n, len(failed)):
        chosen += [kinds[k][depth] for k in order if depth < len(kinds[k])][:n - len(chosen)]
        depth += 1
    return chosen


def read_replay(out: Path) -> dict | None:
    """The summary a replay wrote in ``out``, or None where there is none yet."""
    path = out / SUMMARY
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        # A replay killed while writing: it is flown again.
        return None
    return data if isinstance(data, dict) else None


def is_done(r: Replay, scenario: str) -> bool:
    """Whether ``r.out`` already holds this trial's replay (and its video, if it is wanted)."""
    done = read_replay(r.out)
    return (done is not None and done.get("seed") == r.seed and done.get("camera") == r.camera
            and done.get("scenario") == scenario and all((r.out / p).is_file() for p in PLOTS)
            and (not r.video or (r.out / VIDEO).is_file()))


def same_run(record: dict, replay: dict) -> bool:
    """Whether a replay ended as the campaign's record of the trial did (cause, run-ins, time)."""
    if any(record.get(k) != replay.get(k) for k in ("cause", "attempts")):
        return False
    a, b = record.get("duration_s"), replay.get("duration_s")
    return a is not None and b is not None and math.isclose(a, b, rel_tol=0.0, abs_tol=SAME_END_TOL_S)


def crashed(record: dict) -> bool:
    """Whether the trial crashed outright (a sweep's row of an exception, with no result): its
    replay would raise the same exception, so it is shown, not flown."""
    return record.get("cause") == "error" and record.get("duration_s") is None


def _replay_one(r: Replay) -> None:
    from aircatch.experiments.run_outputs import record_run

    record_run(load_scenario(r.scenario, seed=r.seed), r.out, CameraMode(r.camera), video=r.video)


def replay_all(replays: list[Replay], workers: int = 1, progress: bool = False) -> None:
    """Fly every replay, in ``workers`` processes."""
    from tqdm import tqdm

    bar = tqdm(total=len(replays), unit="replay", desc="failed trials", leave=False,
               disable=not (progress and sys.stderr.isatty()))
    if workers <= 1 or len(replays) <= 1:
        for r in replays:
            _replay_one(r)
            bar.update(1)
    else:
        # Spawned, not forked: the workers render videos through EGL, and a child forked from a
        # process that has rendered before (Mesa's llvmpipe threads hold its locks) waits on them
        # for ever (the whole test suite hung so).
        with ProcessPoolExecutor(max_workers=min(workers, len(replays)),
                                 mp_context=multiprocessing.get_context("spawn")) as ex:
            for _ in ex.map(_replay_one, replays):
                bar.update(1)
    bar.close()
