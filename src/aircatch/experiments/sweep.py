"""`aircatch sweep`: campaigns over a grid, or random draws, of any scenario fields.

A parameter is a dotted path into the scenario as its file spells it (``wind.mean_speed_mps``,
``uavs.grabber.grabber.closing_speed_mps``: a list of UAVs, cameras or objects is indexed by
name) and its values.  Every point is built and validated before the first trial, so a path that
names no field, a value the field refuses, or a field the scenario's ``randomize`` section draws
afresh in every trial (the sweep would not reach the mission) stops the sweep naming it.

Each finished trial is appended to ``trials.jsonl`` in the output folder at once (a crash or a
Ctrl-C loses only the trials in flight); run the same command again and it goes on from there.
The table of all trials, one row each, is ``sweep.parquet`` (pyarrow, the optional extra
``aircatch[sweep]``): the parameters, the point, the seed, the verdict, the cause, the times,
the clearances and, for a trial that crashed, its error.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from aircatch.config.loader import parse_scenario
from aircatch.config.models import Scenario
from aircatch.config.randomize import draw_trial
from aircatch.errors import ScenarioError
from aircatch.experiments.campaign import wilson_interval
from aircatch.experiments.mission_run import CameraMode, run_mission
from aircatch.experiments.trial_pool import RayBackend, run_trials

JOURNAL = "trials.jsonl"
SPEC = "sweep.json"
TABLE = "sweep.parquet"

# What a row keeps of a mission's result (MissionResult's names).
_RESULT_FIELDS = ("captured", "cause", "capture_time_s", "attempts", "duration_s", "min_clearance_m",
                  "min_separation_m", "wall_s", "collision_detail")


@dataclass(frozen=True)
class Param:
    """One swept field: a grid's values, or for random draws either a range (lo, hi) drawn
    uniformly or a list of values drawn from."""

    path: str
    values: tuple | None = None
    span: tuple[float, float] | None = None


def parse_param(spec: str) -> Param:
    """``PATH=V1,V2,...`` (values as YAML scalars; a YAML flow list ``PATH=[[0, 1], [2, 3]]`` for
    values that are lists themselves) or ``PATH=LO:HI`` (a range, for random draws)."""
    path, sep, rest = spec.partition("=")
    path, rest = path.strip(), rest.strip()
    if not sep or not path or not rest:
        raise ScenarioError(f"--param {spec!r}: write PATH=V1,V2,... or PATH=LO:HI")
    try:
        if rest.startswith("["):
            values = yaml.safe_load(rest)
            if not isinstance(values, list) or not values:
                raise ScenarioError(f"--param {path}: {rest!r} is not a list of values")
            return Param(path, tuple(values))
        if ":" in rest and "," not in rest:
            lo, hi = (float(x) for x in rest.split(":"))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ScenarioError(f"--param {path}: range {rest!r} must be two finite numbers, low first")
            return Param(path, span=(lo, hi))
        return Param(path, tuple(yaml.safe_load(v) for v in rest.split(",")))
    except (ValueError, yaml.YAMLError) as e:
        raise ScenarioError(f"--param {path}: cannot read {rest!r} ({e})") from None


def _slot(data: object, key: str, where: str):
    """The container holding ``key`` under ``data`` and the key to set in it."""
    if isinstance(data, dict):
        if key not in data:
            raise ScenarioError(f"{where}{key} names no field (there: {', '.join(sorted(map(str, data)))})")
        return data, key
    if isinstance(data, (list, tuple)):
        names = [x.get("name") if isinstance(x, dict) else None for x in data]
        if key in names:
            return data, names.index(key)
        raise ScenarioError(f"{where}{key} names no element (there: {', '.join(str(n) for n in names)})")
    raise ScenarioError(f"{where}{key}: {where.rstrip('.') or 'the scenario'} has no fields")


def _slot_of(data: dict, path: str):
    """The container holding the dotted path's last key, and that key."""
    *head, last = path.split(".")
    node, where = data, ""
    for key in head:
        box, k = _slot(node, key, where)
        node, where = box[k], f"{where}{key}."
    return _slot(node, last, where)


def _get(data: dict, path: str):
    box, k = _slot_of(data, path)
    return box[k]


def with_fields(scenario: Scenario, values: dict[str, object]) -> Scenario:
    """``scenario`` with each dotted path set to its value, validated as a file would be."""
    data = scenario.model_dump(mode="json")
    for path, value in values.items():
        box, k = _slot_of(data, path)
        box[k] = value
    return parse_scenario(data, f"{scenario.name} with {', '.join(f'{p}={v}' for p, v in values.items())}")


def points(params: list[Param], draws: int | None, seed: int) -> list[dict[str, object]]:
    """The sweep's points: the grid of all values, or ``draws`` random ones from ``seed``."""
    if not params:
        raise ScenarioError("a sweep needs at least one --param")
    paths = [p.path for p in params]
    if len(set(paths)) != len(paths):
        raise ScenarioError(f"--param names a path twice: {paths}")
    if draws is None:
        ranged = [p.path for p in params if p.values is None]
        if ranged:
            raise ScenarioError(f"--param {ranged[0]}: a range LO:HI needs --draws N (a grid takes listed values)")
        return [dict(zip(paths, combo)) for combo in itertools.product(*(p.values for p in params))]
    if draws < 1:
        raise ScenarioError(f"--draws ({draws}) must be at least 1")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        pt = {}
        for p in params:
            pt[p.path] = float(rng.uniform(*p.span)) if p.values is None else p.values[int(rng.integers(len(p.values)))]
        out.append(pt)
    return out


def _scenarios(base: Scenario, pts: list[dict[str, object]]) -> list[Scenario]:
    """Each point's scenario, refusing a swept field that each trial's draw would overwrite."""
    out = []
    for pt in pts:
        sc = with_fields(base, pt)
        if sc.randomize is not None:
            drawn = draw_trial(sc, 0)[0].model_dump(mode="json")
            here = sc.model_dump(mode="json")
            for path in pt:
                if _get(drawn, path) != _get(here, path):
                    raise ScenarioError(f"{path} is drawn afresh in every trial by the scenario's randomize "
                                        "section: sweep that section's range instead")
        out.append(sc)
    return out


def _trial(args: tuple[Scenario, int, int, str]) -> dict:
    scenario, point, seed, camera = args
    row: dict = {"point": point, "seed": seed}
    try:
        r = run_mission(scenario, seed=seed, camera=CameraMode(camera))
        row.update({k: getattr(r, k) for k in _RESULT_FIELDS})
        row["error"] = r.error
    except Exception as e:  # a crash is a row of the sweep, not the end of it
        row.update({k: None for k in _RESULT_FIELDS})
        row.update(captured=False, cause="error", error=f"{type(e).__name__}: {e}")
    return row


@dataclass
class SweepResult:
    points: list[dict[str, object]]
    rows: list[dict]
    wall_s: float
    interrupted: bool = False

    def table(self) -> str:
        paths = list(self.points[0])
        lines = ["| " + " | ".join(paths) + " | trials | success | 95% CI (Wilson) | median capture | errors |",
                 "|" + " --- |" * (len(paths) + 5)]
        for i, pt in enumerate(self.points):
            rows = [r for r in self.rows if r["point"] == i]
            ok = [r for r in rows if r["captured"]]
            lo, hi = wilson_interval(len(ok), len(rows))
            med = f"{np.median([r['capture_time_s'] for r in ok]):.1f} s" if ok else "-"
            err = sum(r["cause"] == "error" for r in rows)
            rate = f"{len(ok)}/{len(rows)}" + (f" ({100 * len(ok) / len(rows):.1f}%)" if rows else "")
            lines.append("| " + " | ".join(str(pt[p]) for p in paths) +
                         f" | {len(rows)} | {rate} | {100 * lo:.1f}-{100 * hi:.1f}% | {med} | {err} |")
        return "\n".join(lines)


def _read_journal(out: Path) -> tuple[list[dict], bool]:
    """The journal's finished trials, and whether its last line is cut short."""
    path = out / JOURNAL
    if not path.exists():
        return [], False
    text = path.read_text()
    rows = []
    for line in text.splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            # A line cut short by a crash mid-write: its trial runs again.
            continue
    return rows, bool(text) and not text.endswith("\n")


def write_table(out: Path, pts: list[dict[str, object]], rows: list[dict]) -> Path:
    """``sweep.parquet``: one row per trial, the point's parameters first."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ScenarioError("the sweep's table needs pyarrow: pip install 'aircatch[sweep]' "
                            f"(the trials are in {out / JOURNAL})") from None
    table = [{**pts[r["point"]], **r} for r in sorted(rows, key=lambda r: (r["point"], r["seed"]))]
    pq.write_table(pa.Table.from_pylist(table), out / TABLE)
    return out / TABLE


def run_sweep(scenario: Scenario, params: list[Param], trials: int, out: Path, workers: int = 1,
              draws: int | None = None, draw_seed: int = 0, camera: CameraMode = CameraMode.MODEL,
              progress: bool = False, ray: RayBackend | None = None) -> SweepResult:
    """Fly ``trials`` seeded missions at every point (in ``workers`` processes or on Ray),
    resuming from ``out``'s journal."""
    from tqdm import tqdm

    if trials < 1:
        raise ScenarioError(f"--trials ({trials}) must be at least 1")
    pts = points(params, draws, draw_seed)
    scenarios = _scenarios(scenario, pts)
    spec = {"scenario": scenario.name, "camera": camera.value, "trials": trials,
            "points": json.loads(json.dumps(pts))}
    out.mkdir(parents=True, exist_ok=True)
    if (out / SPEC).exists():
        old = json.loads((out / SPEC).read_text())
        if old != spec:
            raise ScenarioError(f"{out} holds another sweep ({old['scenario']}, {len(old['points'])} points, "
                                f"{old['trials']} trials each): give a new --out")
    else:
        (out / SPEC).write_text(json.dumps(spec, indent=2))
    journaled, torn = _read_journal(out)
    done = {(r["point"], r["seed"]): r for r in journaled}
    jobs = [(sc, i, s, camera.value) for i, sc in enumerate(scenarios) for s in range(trials) if (i, s) not in done]
    rows = list(done.values())
    t0 = time.perf_counter()
    bar = tqdm(total=len(pts) * trials, initial=len(rows), unit="run", desc=f"sweep {scenario.name}",
               leave=False, disable=not (progress and sys.stderr.isatty()))
    interrupted = False
    with (out / JOURNAL).open("a") as journal:
        if torn:
            journal.write("\n")  # end the line a crash cut short, which was skipped above
        def record(row: dict) -> None:
            journal.write(json.dumps(row) + "\n")
            journal.flush()
            rows.append(row)
            bar.update(1)

        try:
            run_trials(_trial, jobs, workers, record, ray)
        except KeyboardInterrupt:
            interrupted = True
    bar.close()
    write_table(out, pts, rows)
    return SweepResult(pts, rows, time.perf_counter() - t0, interrupted)
