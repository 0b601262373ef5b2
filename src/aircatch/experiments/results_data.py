"""Reading what `aircatch campaign`, `aircatch sweep` and `aircatch reproduce` saved, for the
results page: each folder becomes a :class:`Section` (one campaign or one sweep), checked as it
is read, so that a broken file stops the report with one line naming it.

A campaign folder holds ``campaign.json`` (:func:`campaign.save_campaign`), a sweep folder
``sweep.json`` and ``sweep.parquet`` (:mod:`sweep`), and a reproduce folder one campaign folder
per experiment.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from aircatch.errors import ResultsError
from aircatch.experiments.campaign import CampaignSummary, summarise
from aircatch.experiments.mission_run import CameraMode
from aircatch.experiments.sweep import SPEC, TABLE

CAMPAIGN = "campaign.json"

# What every trial record must hold, and the type each must have (the summary reads them all).
_RUN_FIELDS: dict[str, tuple[type, ...]] = {
    "seed": (int,), "captured": (bool,), "cause": (str,), "capture_time_s": (int, float, type(None)),
    "min_clearance_m": (int, float, type(None)), "min_separation_m": (int, float, type(None)),
}


@dataclass(frozen=True)
class Trial:
    """One failed trial as the page shows it.  ``point`` is the sweep point's index (None in a
    campaign); ``record`` the campaign's run or the sweep's row; ``conditions`` what it drew
    from the scenario's randomize ranges (None: a fixed scenario, or not known)."""

    seed: int
    point: int | None
    record: dict
    conditions: dict | None

    @property
    def key(self) -> str:
        """The trial's name in folder names and page anchors."""
        return f"seed-{self.seed}" if self.point is None else f"point-{self.point}-seed-{self.seed}"


@dataclass(frozen=True)
class Section:
    """One campaign or one sweep.  ``rel`` is its folder relative to the report's input folder;
    ``summary`` covers all its trials; a sweep also has its ``points`` (each a mapping of dotted
    path to value) and one summary per point."""

    kind: str
    rel: Path
    scenario: str
    camera: str
    summary: CampaignSummary
    failed: list[Trial]
    points: list[dict[str, object]] = field(default_factory=list)
    point_summaries: list[CampaignSummary] = field(default_factory=list)


def read_sections(folder: Path) -> list[Section]:
    """The campaign or sweep in ``folder``, or those in its subfolders (a reproduce folder), in
    name order.

    Raises
    ------
    ResultsError
        If the folder does not exist, holds neither (nor do its subfolders), or a file is broken.
    """
    if not folder.is_dir():
        raise ResultsError(f"{folder} is not a folder")
    own = _read_one(folder, Path("."))
    if own is not None:
        return [own]
    found = [s for sub in sorted(p for p in folder.iterdir() if p.is_dir())
             if (s := _read_one(sub, Path(sub.name))) is not None]
    if not found:
        raise ResultsError(f"{folder} is neither a campaign folder ({CAMPAIGN}) nor a sweep folder ({SPEC}), "
                           "and none of its subfolders is one")
    return found


def _read_one(folder: Path, rel: Path) -> Section | None:
    if (folder / CAMPAIGN).is_file():
        return read_campaign(folder / CAMPAIGN, rel)
    if (folder / SPEC).is_file():
        return read_sweep(folder, rel)
    return None


def _load_json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ResultsError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ResultsError(f"{path}: cannot be read ({e})") from None


def _field(data: dict, key: str, kinds: tuple[type, ...], path: Path, where: str = "") -> object:
    """``data[key]``, refusing a missing key or a value of another type (a bool is no number)."""
    if key not in data:
        raise ResultsError(f"{path}: {where}has no {key!r}")
    value = data[key]
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        names = " or ".join("null" if k is type(None) else k.__name__ for k in kinds)
        raise ResultsError(f"{path}: {where}{key!r} is {value!r}, not {names}")
    return value


def _camera(data: dict, path: Path) -> str:
    camera = _field(data, "camera", (str,), path)
    allowed = [m.value for m in CameraMode]
    if camera not in allowed:
        raise ResultsError(f"{path}: 'camera' is {camera!r}, not one of {', '.join(allowed)}")
    return camera


def _check_runs(runs: list, path: Path, what: str) -> None:
    for i, r in enumerate(runs):
        if not isinstance(r, dict):
            raise ResultsError(f"{path}: {what}[{i}] is not a mapping")
        for key, kinds in _RUN_FIELDS.items():
            _field(r, key, kinds, path, f"{what}[{i}] ")


def _described_mapping(path: Path, what: str) -> tuple[dict, str, str]:
    """A JSON file that must be ``what``: its mapping, scenario name and camera mode."""
    data = _load_json(path)
    if not isinstance(data, dict):
        raise ResultsError(f"{path}: not {what}")
    return data, _field(data, "scenario", (str,), path), _camera(data, path)


def read_campaign(path: Path, rel: Path) -> Section:
    """A campaign's section from its ``campaign.json``, whose totals must agree with its runs."""
    data, scenario, camera = _described_mapping(path, "a campaign summary (a mapping with 'runs')")
    runs = _field(data, "runs", (list,), path)
    _check_runs(runs, path, "runs")
    wall = _field(data, "wall_s", (int, float), path)
    summary = summarise(scenario, camera, runs, float(wall))
    for key in ("trials", "successes"):
        saved = _field(data, key, (int,), path)
        if saved != getattr(summary, key):
            raise ResultsError(f"{path}: says {saved} {key} but its runs hold {getattr(summary, key)}")
    failed = [Trial(r["seed"], None, r, r.get("conditions")) for r in sorted(runs, key=lambda r: r["seed"])
              if not r["captured"]]
    return Section("campaign", rel, scenario, camera, summary, failed)


def _read_table(path: Path) -> list[dict]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ResultsError(f"reading {path} needs pyarrow: pip install 'aircatch[sweep]'") from None
    if not path.is_file():
        raise ResultsError(f"{path} is missing: the sweep never finished a batch (run the same `aircatch sweep` "
                           "again to go on and write it)")
    try:
        return pq.read_table(path).to_pylist()
    except (pa.ArrowException, OSError) as e:
        raise ResultsError(f"{path}: not a readable Parquet table ({e})") from None


def read_sweep(folder: Path, rel: Path) -> Section:
    """A sweep's section from its ``sweep.json`` (scenario, camera, points) and its table."""
    spec_path = folder / SPEC
    spec, scenario, camera = _described_mapping(spec_path, "a sweep description (a mapping with 'points')")
    points = _field(spec, "points", (list,), spec_path)
    if not points or not all(isinstance(p, dict) and p for p in points):
        raise ResultsError(f"{spec_path}: 'points' must be a non-empty list of parameter mappings")
    table = folder / TABLE
    rows = _read_table(table)
    _check_runs(rows, table, "row ")
    for i, r in enumerate(rows):
        p = _field(r, "point", (int,), table, f"row {i} ")
        if not 0 <= p < len(points):
            raise ResultsError(f"{table}: row {i} is of point {p}, but {spec_path} has {len(points)} points")
    by_point = [[r for r in rows if r["point"] == i] for i in range(len(points))]
    summaries = [summarise(scenario, camera, rs, _wall(rs)) for rs in by_point]
    failed = [Trial(r["seed"], r["point"], r, None) for r in sorted(rows, key=lambda r: (r["point"], r["seed"]))
              if not r["captured"]]
    return Section("sweep", rel, scenario, camera, summarise(scenario, camera, rows, _wall(rows)), failed,
                   points, summaries)


def _wall(rows: list[dict]) -> float:
    """The trials' wall times, summed: a sweep keeps no time of its own (a crashed trial has none)."""
    return math.fsum(r["wall_s"] for r in rows if isinstance(r.get("wall_s"), (int, float)))
