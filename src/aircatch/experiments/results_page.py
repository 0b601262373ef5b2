"""`aircatch report DIR`: a static HTML page of a campaign, a sweep, or a reproduce folder of
several campaigns (one section each), that opens as a file with no network and no JavaScript.

Each section gives the success rate with its Wilson interval, the failure causes, the capture
times, the collisions and separation failures and the clearances; a sweep adds its success per
point (a line for one parameter, a heat map for a grid of two).  Every failed trial has its
drawn conditions, cause, collision detail and the `aircatch run` command that replays it.  Up
to ``replays`` failed trials of each section are replayed (:mod:`results_replay`) for their
plots, and ``videos`` of them with their video: a page cannot render, so it embeds the videos
that exist and gives, for each other trial, the command that writes its video where the page
looks for it.  Files sit next to ``index.html`` and are linked by relative paths, so the folder
can be moved or archived whole.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from urllib.parse import quote

from aircatch.config import load_scenario
from aircatch.config.randomize import draw_trial
from aircatch.errors import AircatchError
from aircatch.experiments import results_figures as figs
from aircatch.experiments.campaign import CampaignSummary
from aircatch.experiments.mission_run import CameraMode
from aircatch.experiments.results_data import Section, Trial, read_sections
from aircatch.experiments.results_replay import (LOG, PLOTS, SUMMARY, VIDEO, Replay, choose, crashed, is_done,
                                                 read_replay, replay_all, resolve_scenario, same_run,
                                                 scenario_files, write_point_files)
from aircatch.experiments.sweep import with_fields

REPORT_DIR = "report"
PAGE = "index.html"
TRIALS_DIR = "trials"
POINTS_DIR = "points"
# Five replays of a model-mode campaign take well under a minute on two cores and show each of
# the usual two or three causes at least once.
DEFAULT_REPLAYS = 5

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 72em; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 2px solid #4f81bd; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .6em 0; } th, td { border: 1px solid #ccc; padding: .25em .6em; }
th { background: #f0f3f8; text-align: left; } td.num { text-align: right; }
code { background: #f4f4f4; padding: .1em .3em; border-radius: 3px; }
section.trial { border: 1px solid #ddd; border-radius: 6px; padding: .2em 1em 1em; margin: 1em 0; }
img, video { max-width: 100%; } .plots img { max-width: 48%; vertical-align: top; }
table.points td, table.overview td { white-space: nowrap; }
.wide { overflow-x: auto; } .note { color: #555; } .warn { color: #a00; font-weight: bold; } .ok { color: #070; }
"""


@dataclass(frozen=True)
class ReportOptions:
    """What the report replays: ``replays`` failed trials of each section (``videos`` of them
    with their video), in ``workers`` processes; ``scenario_files`` are scenario files for the
    campaigns whose scenario is not a packaged one; rendered-camera campaigns are replayed only
    with ``replay_render`` (minutes per trial)."""

    replays: int = DEFAULT_REPLAYS
    videos: int = 0
    workers: int = 1
    scenario_files: tuple[str, ...] = ()
    replay_render: bool = False
    progress: bool = False

    def __post_init__(self) -> None:
        for name, least in (("replays", 0), ("videos", 0), ("workers", 1)):
            if getattr(self, name) < least:
                raise AircatchError(f"{name} must be at least {least}, got {getattr(self, name)}")


@dataclass
class _Plan:
    """A section with what the page needs beyond its records: each failed trial's replay (None
    where its scenario is unknown), its drawn conditions, and the trials flown for this report."""

    section: Section
    folder: Path
    replays: dict[str, Replay | None]
    conditions: dict[str, dict | None]
    chosen: list[str] = field(default_factory=list)
    note: str | None = None


@dataclass(frozen=True)
class Report:
    """The page written, the sections it shows, and how many replays were flown for it."""

    page: Path
    sections: list[Section]
    flown: int


def write_report(folder: Path, out: Path | None = None, options: ReportOptions = ReportOptions()) -> Report:
    """Read ``folder``, replay what ``options`` asks for and write ``out/index.html``
    (default ``folder/report``).

    Raises
    ------
    ResultsError
        If the folder holds no campaign or sweep, or one of its files is broken.
    ScenarioError
        If a scenario file given in ``options`` is invalid.
    """
    sections = read_sections(folder)
    out = folder / REPORT_DIR if out is None else out
    files = scenario_files(list(options.scenario_files))
    plans = [_plan(s, out / s.rel, files, options) for s in sections]
    pending = [r for p in plans for k in p.chosen
               if (r := p.replays[k]) is not None and not is_done(r, p.section.scenario)]
    replay_all(pending, options.workers, options.progress)
    body = [_overview(plans)] if len(plans) > 1 else []
    body += [_section(i, p, out) for i, p in enumerate(plans)]
    out.mkdir(parents=True, exist_ok=True)
    page = out / PAGE
    page.write_text(_document(f"aircatch results: {folder.resolve().name}", body))
    return Report(page, sections, len(pending))


def _plan(section: Section, folder: Path, files: dict[str, str], options: ReportOptions) -> _Plan:
    ref = resolve_scenario(section.scenario, files)
    refs: dict[int | None, str] = {}
    conditions = {t.key: t.conditions for t in section.failed}
    if ref is not None and section.kind == "sweep":
        base = load_scenario(ref)
        scenarios = [with_fields(base, pt) for pt in section.points]
        paths = write_point_files(scenarios, folder / POINTS_DIR)
        refs = {i: str(p) for i, p in enumerate(paths)}
        # The sweep's table keeps no drawn conditions: the draw is cheap and repeats exactly.
        conditions = {t.key: draw_trial(scenarios[t.point], t.seed)[1] for t in section.failed}
    elif ref is not None:
        refs = {None: ref}
    replays = {t.key: None if ref is None else Replay(refs[t.point], t.seed, section.camera,
                                                      folder / TRIALS_DIR / t.key, False)
               for t in section.failed}
    plan = _Plan(section, folder, replays, conditions)
    if ref is None:
        plan.note = (f"{section.scenario} is not a packaged scenario and no --scenario file declares that name: "
                     "its failed trials cannot be replayed here.")
        return plan
    if section.camera == CameraMode.RENDER.value and not options.replay_render:
        plan.note = ("rendered-camera trials take minutes each to replay: --replay-render replays them "
                     "(the commands below replay one).")
        return plan
    flyable = [t for t in section.failed if not crashed(t.record)]
    chosen = choose(flyable, max(options.replays, options.videos))
    plan.chosen = [t.key for t in chosen]
    for k in plan.chosen[:options.videos]:
        replays[k] = replace(replays[k], video=True)
    return plan


# --- HTML --------------------------------------------------------------------------------------

def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def _attrs(attrs: dict[str, object]) -> str:
    return "".join(f' {k.rstrip("_").replace("_", "-")}="{_e(v)}"' for k, v in attrs.items() if v is not None)


def _tag(name: str, body: str = "", **attrs: object) -> str:
    """An element; ``body`` is HTML already (escape text with :func:`_e`)."""
    return f"<{name}{_attrs(attrs)}>{body}</{name}>"


def _table(header: list[str], rows: list[list[str]], **attrs: object) -> str:
    """A table; cells are HTML already."""
    head = _tag("tr", "".join(_tag("th", _e(h)) for h in header))
    return _tag("table", head + "".join(_tag("tr", "".join(_tag("td", c) for c in r)) for r in rows), **attrs)


def _href(path: Path, out: Path) -> str:
    return quote(path.relative_to(out).as_posix())


def _img(path: Path, out: Path, alt: str) -> str:
    src = _href(path, out)
    return _tag("a", f'<img src="{_e(src)}" alt="{_e(alt)}">', href=src)


def _stat(name: str, text: str) -> str:
    return _tag("span", _e(text), data_stat=name)


def _seconds(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f} s"


def _metres(x: float | None) -> str:
    return "-" if x is None or x == float("inf") else f"{x:.2f} m"


def _value(v: object) -> str:
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def _rate(s: CampaignSummary) -> tuple[str, str, str]:
    """Successes/trials, the rate and the Wilson interval, as the page writes them."""
    lo, hi = s.wilson95
    return f"{s.successes}/{s.trials}", f"{100 * s.success_rate:.1f} %", f"{100 * lo:.1f}-{100 * hi:.1f} %"


def _document(title: str, body: list[str]) -> str:
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{_e(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            f"{_tag('h1', _e(title))}\n" + "\n".join(body) + "\n</body>\n</html>\n")


def _overview(plans: list[_Plan]) -> str:
    rows = []
    for i, p in enumerate(plans):
        s = p.section
        k, rate, ci = _rate(s.summary)
        rows.append([_tag("a", _e(s.rel.as_posix()), href=f"#s{i}"), _e(s.kind), _e(s.scenario), _e(s.camera),
                     f"{_e(k)} ({_e(rate)})", _e(ci), _e(s.summary.collisions), _e(s.summary.separations)])
    return _tag("section", _tag("h2", "Overview") + _table(
        ["folder", "kind", "scenario", "camera", "success", "95% CI (Wilson)", "collisions", "separation failures"],
        rows, class_="overview"), id="overview")


def _summary_table(s: CampaignSummary) -> str:
    k, rate, ci = _rate(s)
    rows = [("trials", _stat("trials", str(s.trials))),
            ("captured", f"{_stat('successes', str(s.successes))} of {_e(s.trials)} ({_stat('success_rate', rate)})"),
            ("95% CI (Wilson)", _stat("wilson95", ci)),
            ("median capture", _stat("median_capture_s", _seconds(s.median_capture_s))),
            ("90th percentile capture", _stat("p90_capture_s", _seconds(s.p90_capture_s))),
            ("collisions", _stat("collisions", str(s.collisions))),
            ("separation failures", _stat("separations", str(s.separations))),
            ("closest to the target drone", _stat("min_clearance_m", _metres(s.min_clearance_m))),
            ("closest between our UAVs", _stat("min_separation_m", _metres(s.min_separation_m))),
            ("wall time of the trials", _e(_seconds(s.wall_s)))]
    return _tag("table", "".join(_tag("tr", _tag("th", _e(h)) + _tag("td", c)) for h, c in rows), class_="summary")


def _causes(p: _Plan, out: Path) -> str:
    s = p.section.summary
    if not s.causes:
        return _tag("h3", "Failure causes") + _tag("p", "No trial failed.", class_="note")
    rows = [[_e(c), _tag("span", _e(n), data_cause=c)] for c, n in sorted(s.causes.items(), key=lambda kv: (-kv[1], kv[0]))]
    fig = figs.cause_bars(s.causes, p.folder / "fig-causes.png")
    return _tag("h3", "Failure causes") + _table(["cause", "trials"], rows, class_="causes") + \
        _tag("p", _img(fig, out, "failure causes"))


def _captures(p: _Plan, out: Path) -> str:
    times = [r["capture_time_s"] for r in p.section.summary.runs if r["captured"]]
    if not times:
        return _tag("h3", "Capture times") + _tag("p", "No capture.", class_="note")
    fig = figs.capture_histogram(times, p.folder / "fig-capture.png")
    return _tag("h3", "Capture times") + _tag("p", _img(fig, out, "capture times"))


def _fouls(i: int, p: _Plan) -> str:
    fouls = [t for t in p.section.failed if t.record["cause"] in ("collision", "separation")]
    if not fouls:
        return _tag("h3", "Collisions and separation failures") + _tag("p", "None.", class_="note")
    rows = [[_tag("a", _e(_trial_name(t)), href=f"#s{i}-{t.key}"), _e(t.record["cause"]),
             _e(t.record.get("collision_detail") or "-"), _e(_metres(t.record["min_clearance_m"])),
             _e(_metres(t.record["min_separation_m"]))] for t in fouls]
    return _tag("h3", "Collisions and separation failures") + _table(
        ["trial", "cause", "what struck what", "closest to the target drone", "closest between our UAVs"], rows,
        class_="fouls")


def _points(p: _Plan, out: Path) -> str:
    s = p.section
    paths = list(s.points[0])
    rows = []
    for i, (pt, ps) in enumerate(zip(s.points, s.point_summaries)):
        k, rate, ci = _rate(ps)
        errors = ps.causes.get("error", 0)
        rows.append([_e(i)] + [_e(_value(pt[q])) for q in paths] +
                    [_stat("trials", str(ps.trials)), f"{_stat('successes', str(ps.successes))}/{_e(ps.trials)} "
                     f"({_e(rate)})", _stat("wilson95", ci), _e(_seconds(ps.median_capture_s)),
                     _e(ps.collisions), _e(ps.separations), _e(errors), _e(_metres(ps.min_clearance_m))])
    table = _table(["point", *paths, "trials", "success", "95% CI (Wilson)", "median capture", "collisions",
                    "separation failures", "errors", "closest to the target drone"], rows, class_="points")
    fig_path = p.folder / "fig-success.png"
    if len(paths) == 1:
        fig = figs.success_line([pt[paths[0]] for pt in s.points], s.point_summaries, paths[0], fig_path)
    elif len(paths) == 2 and figs.is_grid(s.points):
        fig = figs.success_heatmap(s.points, s.point_summaries, fig_path)
    elif len(paths) == 2 and all(figs.is_number(pt[q]) for pt in s.points for q in paths):
        fig = figs.success_scatter(s.points, s.point_summaries, fig_path)
    else:
        fig = None
    shown = _tag("p", _img(fig, out, "success per point")) if fig else \
        _tag("p", "More than two parameters (or two not on a grid nor numeric): the table only.", class_="note")
    return _tag("h3", "Success per point") + _tag("div", table, class_="wide") + shown


def _trial_name(t: Trial) -> str:
    return f"seed {t.seed}" if t.point is None else f"point {t.point}, seed {t.seed}"


def _facts(t: Trial) -> str:
    r = t.record
    rows = [("cause", _tag("span", _e(r["cause"]), data_field="cause"))]
    if r.get("collision_detail"):
        rows.append(("what struck what", _e(r["collision_detail"])))
    if r.get("error"):
        rows.append(("error", _e(r["error"])))
    rows += [("run-ins", _e(r.get("attempts", "-"))), ("ended at", _e(_seconds(r.get("duration_s")))),
             ("closest to the target drone", _e(_metres(r["min_clearance_m"]))),
             ("closest between our UAVs", _e(_metres(r["min_separation_m"])))]
    return _tag("table", "".join(_tag("tr", _tag("th", _e(h)) + _tag("td", c)) for h, c in rows), class_="facts")


def _conditions(cond: dict | None, known: bool) -> str:
    if cond:
        rows = [[_e(k), _e(_value(v))] for k, v in cond.items()]
        return _tag("h5", "Drawn conditions") + _table(["condition", "value"], rows, class_="conditions")
    if known:
        return _tag("p", "A fixed scenario: this trial drew no conditions.", class_="note")
    return _tag("p", "Drawn conditions unknown: the sweep's table does not keep them and its scenario is not "
                     "known here (give --scenario FILE).", class_="note")


def _replayed(t: Trial, r: Replay, scenario: str, out: Path) -> str:
    """The replay's plots, files and video where its folder holds them; else how to make them."""
    video_cmd = _tag("code", _e(r.command(with_out=True)), class_="render")
    if not is_done(replace(r, video=False), scenario):
        return _tag("p", "No replay in this page's folder yet: " + video_cmd +
                    " writes its plots and video where this page looks for them; then run the report again.",
                    class_="note")
    done = read_replay(r.out)
    check = (_tag("p", "Replayed: it ended as the record says.", class_="ok") if same_run(t.record, done) else
             _tag("p", f"Replayed, but it ended otherwise ({done.get('cause')} at "
                       f"{_seconds(done.get('duration_s'))}): the code has changed since these trials were flown.",
                  class_="warn", data_check="mismatch"))
    plots = _tag("div", "".join(_img(r.out / f, out, f"{_trial_name(t)}: {f}") for f in PLOTS), class_="plots")
    links = [_tag("a", _e(f), href=_href(r.out / f, out)) for f in (SUMMARY, LOG) if (r.out / f).is_file()]
    files = _tag("p", "Files: " + ", ".join(links) + " (run.mcap opens in Foxglove).")
    if (r.out / VIDEO).is_file():
        video = _tag("video", "", src=_href(r.out / VIDEO, out), controls="controls", preload="metadata")
    else:
        video = _tag("p", "Video not rendered: " + video_cmd + " renders it here; then run the report again.", class_="note")
    return check + plots + files + video


def _trial(i: int, p: _Plan, t: Trial, out: Path) -> str:
    s, r = p.section, p.replays[t.key]
    parts = [_tag("h4", _e(f"{_trial_name(t)}: {t.record['cause']}"))]
    if t.point is not None:
        pt = s.points[t.point]
        parts.append(_tag("p", "At " + ", ".join(f"{_e(k)} = {_e(_value(v))}" for k, v in pt.items()) + "."))
    parts.append(_facts(t))
    parts.append(_conditions(p.conditions[t.key], known=r is not None))
    if r is None:
        parts.append(_tag("p", f"Replay: not possible here ({_e(s.scenario)} is not a scenario aircatch can load).",
                          class_="note"))
    else:
        parts.append(_tag("p", "Replay: " + _tag("code", _e(r.command()), class_="replay")))
        if crashed(t.record):
            parts.append(_tag("p", "It crashed; the command above raises the same error.", class_="note"))
        else:
            parts.append(_replayed(t, r, s.scenario, out))
    return _tag("section", "".join(parts), class_="trial", id=f"s{i}-{t.key}", data_seed=t.seed,
                data_point=t.point)


def _failed(i: int, p: _Plan, out: Path) -> str:
    s = p.section
    head = _tag("h3", f"Failed trials ({len(s.failed)})")
    if not s.failed:
        return head + _tag("p", "None.", class_="note")
    rows = [[_tag("a", _e(_trial_name(t)), href=f"#s{i}-{t.key}"), _e(t.record["cause"]),
             _e(t.record.get("collision_detail") or "-"), "yes" if t.key in p.chosen else "-"] for t in s.failed]
    index = _table(["trial", "cause", "what struck what", "replayed by this report"], rows, class_="failed")
    note = _tag("p", _e(p.note), class_="note") if p.note else ""
    return head + note + index + "".join(_trial(i, p, t, out) for t in s.failed)


def _section(i: int, p: _Plan, out: Path) -> str:
    s = p.section
    n = f", {len(s.points)} points" if s.kind == "sweep" else ""
    head = _tag("h2", _e(f"{s.kind}: {s.scenario} ({s.camera} cameras{n})"))
    parts = [head]
    if s.rel != Path("."):
        parts.append(_tag("p", f"Folder {_tag('code', _e(s.rel.as_posix()))}.", class_="note"))
    parts.append(_summary_table(s.summary))
    if s.kind == "sweep":
        parts.append(_points(p, out))
    parts += [_causes(p, out), _captures(p, out), _fouls(i, p), _failed(i, p, out)]
    return _tag("section", "\n".join(parts), class_="section", id=f"s{i}", data_kind=s.kind)
