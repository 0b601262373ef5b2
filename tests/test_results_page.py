"""`aircatch report`: the page's numbers are the campaign's and the sweep's, every failed trial
has its conditions and replay command, the figures it links exist, the same folder gives the
same page, the replays are chosen cause by cause, and a folder that is no campaign or sweep, or a
broken file, stops it in one line naming the problem.  Nothing here flies a mission (--replay 0);
test_results_browser.py replays real trials and opens the page in Chromium."""

from __future__ import annotations

import json
import shutil
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from aircatch.cli import main
from aircatch.config import load_scenario
from aircatch.config.randomize import draw_trial
from aircatch.errors import ResultsError
from aircatch.experiments.campaign import save_campaign, summarise, wilson_interval
from aircatch.experiments.results_data import Trial
from aircatch.experiments.results_page import ReportOptions, write_report
from aircatch.experiments.results_replay import choose
from aircatch.experiments.sweep import SPEC, with_fields, write_table

NO_REPLAYS = ReportOptions(replays=0)
CAUSES = ("captured", "captured", "missed_in_terminal_phase", "collision", "time_out")
_VOID = {"img", "meta", "br", "hr", "input", "link", "source"}


class Node:
    def __init__(self, tag: str, attrs: dict[str, str | None]) -> None:
        self.tag, self.attrs, self.children = tag, attrs, []

    def text(self) -> str:
        return "".join(c if isinstance(c, str) else c.text() for c in self.children)

    def all(self, tag: str | None = None, **attrs: str) -> list[Node]:
        """Descendants with that tag and those attribute values (``class_`` for class)."""
        want = {k.rstrip("_").replace("_", "-"): v for k, v in attrs.items()}
        out = []
        for c in self.children:
            if isinstance(c, Node):
                if (tag is None or c.tag == tag) and all(c.attrs.get(k) == v for k, v in want.items()):
                    out.append(c)
                out += c.all(tag, **attrs)
        return out

    def one(self, tag: str | None = None, **attrs: str) -> Node:
        found = self.all(tag, **attrs)
        assert len(found) == 1, f"{len(found)} <{tag} {attrs}> elements"
        return found[0]


class Dom(HTMLParser):
    """The page as a tree, strictly: every non-void element must be closed in order."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.root = Node("#root", {})
        self.stack = [self.root]
        self.feed(text)
        self.close()
        assert self.stack == [self.root], f"unclosed: {[n.tag for n in self.stack[1:]]}"

    def handle_starttag(self, tag, attrs):
        node = Node(tag, dict(attrs))
        self.stack[-1].children.append(node)
        if tag not in _VOID:
            self.stack.append(node)

    def handle_endtag(self, tag):
        assert self.stack[-1].tag == tag, f"</{tag}> closes <{self.stack[-1].tag}>"
        self.stack.pop()

    def handle_data(self, data):
        self.stack[-1].children.append(data)


def page(path: Path) -> Node:
    return Dom(path.read_text()).root


def stat(node: Node, name: str) -> str:
    return node.all("span", data_stat=name)[0].text()


def synthetic_runs(n: int, seed: int, scenario: str = "static") -> list[dict]:
    """Campaign records of drawn outcomes (as campaign._one gives them), with conditions."""
    rng = np.random.default_rng(seed)
    runs = []
    for s in range(n):
        cause = CAUSES[int(rng.integers(len(CAUSES)))]
        runs.append({
            "scenario": scenario, "seed": s, "camera": "model", "captured": cause == "captured", "cause": cause,
            "capture_time_s": float(rng.uniform(10, 60)) if cause == "captured" else None, "attempts": 1,
            "min_clearance_m": float(rng.uniform(0.2, 3)), "duration_s": float(rng.uniform(20, 90)),
            "wall_s": 1.0, "comms": {}, "error": None,
            "collision_detail": "target rod (target_rod) struck <grabber> & co" if cause == "collision" else None,
            "min_separation_m": None,
            "conditions": {"wind_mps": round(float(rng.uniform(0, 5)), 1), "target_center_m": [s, 2.5, 8.0]}})
    return runs


@pytest.fixture
def campaign_dir(tmp_path: Path) -> Path:
    out = tmp_path / "camp"
    save_campaign(summarise("static", "model", synthetic_runs(30, 3), 12.0), out)
    return out


def test_the_page_shows_the_campaigns_numbers_and_each_failed_trial(campaign_dir, tmp_path):
    saved = json.loads((campaign_dir / "campaign.json").read_text())
    rep = write_report(campaign_dir, tmp_path / "page", NO_REPLAYS)
    root = page(rep.page)
    sec = root.one("section", id="s0")
    assert int(stat(sec, "trials")) == saved["trials"] and int(stat(sec, "successes")) == saved["successes"]
    lo, hi = saved["wilson95"]
    assert (lo, hi) == pytest.approx(wilson_interval(saved["successes"], saved["trials"]))
    assert stat(sec, "wilson95") == f"{100 * lo:.1f}-{100 * hi:.1f} %"
    assert stat(sec, "median_capture_s") == f"{saved['median_capture_s']:.1f} s"
    assert int(stat(sec, "collisions")) == saved["collisions"]
    assert {n.attrs["data-cause"]: int(n.text()) for n in sec.all("span")
            if "data-cause" in n.attrs} == saved["causes"]
    failed = [r for r in saved["runs"] if not r["captured"]]
    trials = sec.all("section", class_="trial")
    assert [int(t.attrs["data-seed"]) for t in trials] == [r["seed"] for r in failed]
    for r, t in zip(failed, trials):
        assert t.one("span", data_field="cause").text() == r["cause"]
        rows = [[td.text() for td in tr.all("td")] for tr in t.one("table", class_="conditions").all("tr")[1:]]
        assert rows == [[k, json.dumps(v) if isinstance(v, list) else str(v)] for k, v in r["conditions"].items()]
        assert t.one("code", class_="replay").text() == f"aircatch run static --seed {r['seed']} --camera model"
        # Not replayed (--replay 0): the command that writes its plots and video where the page looks.
        assert t.one("code", class_="render").text().endswith(f"--out {tmp_path / 'page' / 'trials' / ('seed-%d' % r['seed'])}")
        assert not t.all("img") and not t.all("video")
        if r["collision_detail"]:
            assert r["collision_detail"] in t.text()  # shown as text, not parsed as an element
    assert not root.all("grabber")
    for img in root.all("img"):
        assert (rep.page.parent / img.attrs["src"]).is_file()
    assert len(sec.all("img")) == 2  # the causes and the capture times


def test_the_report_command_writes_the_page(campaign_dir, tmp_path, capsys):
    saved = json.loads((campaign_dir / "campaign.json").read_text())
    assert main(["report", str(campaign_dir), "--replay", "0", "--out", str(tmp_path / "p")]) == 0
    failed = sum(not r["captured"] for r in saved["runs"])
    assert capsys.readouterr().out.strip() == \
        f"1 section(s), {failed} failed trial(s), 0 replayed now; page: {tmp_path / 'p' / 'index.html'}"
    assert int(stat(page(tmp_path / "p" / "index.html"), "successes")) == saved["successes"]


def test_the_same_folder_gives_the_same_page(campaign_dir, tmp_path):
    first = write_report(campaign_dir, tmp_path / "page", NO_REPLAYS).page
    html, figures = first.read_text(), {p.name: p.read_bytes() for p in first.parent.glob("*.png")}
    shutil.rmtree(first.parent)
    again = write_report(campaign_dir, tmp_path / "page", NO_REPLAYS).page
    assert again.read_text() == html
    assert {p.name: p.read_bytes() for p in again.parent.glob("*.png")} == figures


def _failed(causes: list[str], point: int | None = None) -> list[Trial]:
    return [Trial(s, point, {"cause": c}, None) for s, c in enumerate(causes)]


def test_replays_take_each_cause_in_turn_the_commonest_first():
    failed = _failed(["missed", "collision", "missed", "time_out", "missed", "collision"])
    assert [(t.seed, t.record["cause"]) for t in choose(failed, 4)] == \
        [(0, "missed"), (1, "collision"), (3, "time_out"), (2, "missed")]
    assert sorted(t.seed for t in choose(failed, 10)) == list(range(6))
    assert choose(failed, 0) == []
    # In a sweep a kind is a cause at one point: each point's failures are shown.
    both = _failed(["missed"] * 3, point=0) + _failed(["missed"], point=1)
    assert {t.point for t in choose(both, 2)} == {0, 1}


def _sweep(folder: Path, params: dict[str, list], trials: int, seed: int) -> tuple[list[dict], list[dict]]:
    """A sweep folder of the static scenario with drawn outcomes, as `aircatch sweep` writes it."""
    import itertools

    pts = [dict(zip(params, combo)) for combo in itertools.product(*params.values())]
    folder.mkdir(parents=True)
    (folder / SPEC).write_text(json.dumps({"scenario": "static", "camera": "model", "trials": trials, "points": pts}))
    rows = []
    for i in range(len(pts)):
        for r in synthetic_runs(trials, seed + i):
            rows.append({"point": i, **{k: r[k] for k in ("seed", "captured", "cause", "capture_time_s", "attempts",
                                                          "duration_s", "min_clearance_m", "min_separation_m",
                                                          "wall_s", "collision_detail", "error")}})
    write_table(folder, pts, rows)
    return pts, rows


@pytest.mark.parametrize("params, figure", [
    ({"uavs.grabber.grabber.closing_speed_mps": [1.0, 1.4], "sim.duration_s": [60, 90, 120]}, True),
    ({"uavs.grabber.grabber.closing_speed_mps": [1.0, 1.2, 1.4]}, True),
    ({"uavs.grabber.grabber.closing_speed_mps": [1.0, 1.4], "sim.duration_s": [60, 90],
      "sim.guidance_rate_hz": [20, 25]}, False),
])
def test_a_sweep_shows_success_per_point_and_the_conditions_its_failed_trials_drew(tmp_path, params, figure):
    pts, rows = _sweep(tmp_path / "sw", params, 6, 11)
    rep = write_report(tmp_path / "sw", tmp_path / "page", NO_REPLAYS)
    sec = page(rep.page).one("section", id="s0", data_kind="sweep")
    table = sec.one("table", class_="points")
    for i, tr in enumerate(table.all("tr")[1:]):
        mine = [r for r in rows if r["point"] == i]
        assert int(stat(tr, "successes")) == sum(r["captured"] for r in mine) and int(stat(tr, "trials")) == len(mine)
        lo, hi = wilson_interval(sum(r["captured"] for r in mine), len(mine))
        assert stat(tr, "wilson95") == f"{100 * lo:.1f}-{100 * hi:.1f} %"
    assert bool(sec.all("img", alt="success per point")) == figure
    static = load_scenario("static")
    trials = sec.all("section", class_="trial")
    assert len(trials) == sum(not r["captured"] for r in rows)
    for t in trials:
        point, seed = int(t.attrs["data-point"]), int(t.attrs["data-seed"])
        drawn = draw_trial(with_fields(static, pts[point]), seed)[1]
        shown = {tr.all("td")[0].text(): tr.all("td")[1].text() for tr in t.one("table", class_="conditions").all("tr")[1:]}
        assert shown == {k: json.dumps(v) if isinstance(v, list) else str(v) for k, v in drawn.items()}
        # The point's scenario is written as a file, so that `aircatch run` replays the trial.
        cmd = t.one("code", class_="replay").text().split()
        assert cmd[:2] == ["aircatch", "run"] and cmd[3:] == ["--seed", str(seed), "--camera", "model"]
        assert load_scenario(cmd[2]) == with_fields(static, pts[point])


def test_a_reproduce_folder_gets_one_section_per_campaign(tmp_path):
    for name, seed in (("static-model", 1), ("moving-model", 2)):
        save_campaign(summarise(name.split("-")[0], "model", synthetic_runs(8, seed, name.split("-")[0]), 1.0),
                      tmp_path / "rep" / name)
    root = page(write_report(tmp_path / "rep", options=NO_REPLAYS).page)
    rows = root.one("table", class_="overview").all("tr")[1:]
    assert [r.all("td")[0].text() for r in rows] == ["moving-model", "static-model"]
    for i, name in enumerate(["moving-model", "static-model"]):
        saved = json.loads((tmp_path / "rep" / name / "campaign.json").read_text())
        assert int(stat(root.one("section", id=f"s{i}"), "successes")) == saved["successes"]
        assert root.all("img", src=f"{name}/fig-causes.png")


def test_a_campaign_of_an_unknown_scenario_is_shown_without_replays(tmp_path):
    save_campaign(summarise("mine", "model", synthetic_runs(6, 5, "mine"), 1.0), tmp_path / "c")
    root = page(write_report(tmp_path / "c", options=ReportOptions(replays=3)).page)
    assert "mine is not a packaged scenario" in root.text()
    assert not root.all("code", class_="replay") and root.all("section", class_="trial")


def _corrupt(campaign_dir: Path, change) -> Path:
    data = json.loads((campaign_dir / "campaign.json").read_text())
    change(data)
    (campaign_dir / "campaign.json").write_text(json.dumps(data))
    return campaign_dir


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("runs"), r"campaign.json: has no 'runs'"),
    (lambda d: d["runs"][3].pop("cause"), r"campaign.json: runs\[3\] has no 'cause'"),
    (lambda d: d["runs"][2].update(captured="yes"), r"runs\[2\] 'captured' is 'yes', not bool"),
    (lambda d: d.update(successes=d["successes"] + 1), r"says \d+ successes but its runs hold \d+"),
    (lambda d: d.update(camera="infrared"), r"'camera' is 'infrared', not one of render, model"),
])
def test_a_broken_campaign_file_is_named(tmp_path, campaign_dir, change, message):
    with pytest.raises(ResultsError, match=message):
        write_report(_corrupt(campaign_dir, change), tmp_path / "page", NO_REPLAYS)


def test_bad_folders_are_one_line_errors(tmp_path, campaign_dir, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is neither a campaign folder (campaign.json) nor a sweep folder" in err
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    text = (campaign_dir / "campaign.json").read_text()
    (campaign_dir / "campaign.json").write_text(text[:len(text) // 2])
    assert main(["report", str(campaign_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("aircatch: error: ") and "campaign.json: not valid JSON" in err and err.count("\n") == 1
    assert main(["report", str(tmp_path / "empty"), "--replay", "-1"]) == 2
    assert "replays must be at least 0" in capsys.readouterr().err


def test_broken_sweeps_are_named(tmp_path, monkeypatch):
    pts, _ = _sweep(tmp_path / "sw", {"sim.duration_s": [60, 90]}, 3, 0)
    table = tmp_path / "sw" / "sweep.parquet"
    good = table.read_bytes()
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "pyarrow", None)
        with pytest.raises(ResultsError, match=r"sweep.parquet needs pyarrow: pip install 'aircatch\[sweep\]'"):
            write_report(tmp_path / "sw", tmp_path / "page", NO_REPLAYS)
    table.write_bytes(b"not parquet at all")
    with pytest.raises(ResultsError, match="sweep.parquet: not a readable Parquet table"):
        write_report(tmp_path / "sw", tmp_path / "page", NO_REPLAYS)
    table.unlink()
    with pytest.raises(ResultsError, match="sweep.parquet is missing"):
        write_report(tmp_path / "sw", tmp_path / "page", NO_REPLAYS)
    table.write_bytes(good)
    (tmp_path / "sw" / SPEC).write_text(json.dumps({"scenario": "static", "camera": "model", "trials": 3,
                                                    "points": pts[:1]}))
    with pytest.raises(ResultsError, match=r"row 3 is of point 1, but .*sweep.json has 1 points"):
        write_report(tmp_path / "sw", tmp_path / "page", NO_REPLAYS)
