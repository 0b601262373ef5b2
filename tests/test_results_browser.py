"""`aircatch report` of a real campaign and a real sweep, opened in headless Chromium: no console
errors, every figure and the video load, the numbers are the saved ones, a failed trial shows
its conditions and replay command, and each replay ends as its trial did (a record altered
after the fact is flagged).

Needs Debian's chromium and chromium-driver (`make test` installs them where it can); Selenium
is pointed at them, so it never downloads a driver."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import yaml

from aircatch.config import load_scenario, scenario_path
from aircatch.experiments.campaign import run_campaign, save_campaign
from aircatch.experiments.results_page import ReportOptions, write_report
from aircatch.experiments.sweep import parse_param, run_sweep

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
# The static scenario cut short at about its capture times (15.6-18.5 s for trials 0-3): some
# trials capture, others run out of time, and each takes a couple of seconds.
DURATION_S = 17.5
TRIALS = 5
# Seconds to wait for the browser to read the video's header.
VIDEO_WAIT_S = 10.0

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()),
                       reason=f"no {CHROMIUM} and {CHROMEDRIVER} (apt-get install chromium chromium-driver; "
                              "`make test` does it where apt-get runs as root)"),
]


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict:
    """A folder holding a 5-trial campaign and a 2 x 2 sweep of a short static scenario, and its report."""
    root = tmp_path_factory.mktemp("results")
    data = yaml.safe_load(scenario_path("static").read_text())
    data.update(name="static_short", sim={**data.get("sim", {}), "duration_s": DURATION_S})
    file = root / "static_short.yaml"
    file.write_text(yaml.safe_dump(data))
    sc = load_scenario(file)
    summary = run_campaign(sc, TRIALS)
    assert 0 < summary.successes < TRIALS, "the campaign needs captures and failures: change DURATION_S"
    save_campaign(summary, root / "folder" / "a-campaign")
    run_sweep(sc, [parse_param("uavs.grabber.grabber.closing_speed_mps=1.0,1.4"),
                   parse_param(f"sim.duration_s={DURATION_S - 1},{DURATION_S}")], 1, root / "folder" / "b-sweep")
    # One failed trial's record altered after the fact: its replay must not pass for it.
    path = root / "folder" / "a-campaign" / "campaign.json"
    saved = json.loads(path.read_text())
    altered = next(r for r in saved["runs"] if not r["captured"])
    altered["duration_s"] += 1.0
    path.write_text(json.dumps(saved))
    rep = write_report(root / "folder", root / "page",
                       ReportOptions(replays=TRIALS, videos=1, workers=2, scenario_files=(str(file),)))
    return {"page": rep.page, "campaign": saved, "altered": altered["seed"], "file": str(file),
            "sweep": [json.loads(line) for line in (root / "folder" / "b-sweep" / "trials.jsonl").read_text().splitlines()]}


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    yield driver
    driver.quit()


def _open(browser, page: Path) -> list[dict]:
    """Load the page and wait for its images; the console's SEVERE entries."""
    browser.get(page.resolve().as_uri())
    browser.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "Promise.all(Array.from(document.images).map(i => i.complete ? 0 :"
        " new Promise(r => { i.onload = i.onerror = r; }))).then(done);")
    return [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]


def _images(browser) -> list[tuple[str, int]]:
    return browser.execute_script("return Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])")


def test_the_page_loads_whole_in_chromium(results, browser):
    from selenium.webdriver.common.by import By

    assert _open(browser, results["page"]) == []
    images = _images(browser)
    # Each section's causes and capture times (where it has failures, captures), the sweep's
    # success per point, and two plots per replayed trial.
    sweep = results["sweep"]
    figures = 2 + 1 + any(not r["captured"] for r in sweep) + any(r["captured"] for r in sweep)
    replayed = len(browser.find_elements(By.CSS_SELECTOR, "p.ok, p[data-check]"))
    assert len(images) == figures + 2 * replayed and replayed > 0
    assert all(width > 0 for _, width in images), images
    # --videos 1: one video in each section (both have failed trials), decoded by the browser.
    assert len(browser.find_elements(By.TAG_NAME, "video")) == 2
    ready = "return Array.from(document.querySelectorAll('video')).every(v => v.readyState >= 1)"
    deadline = time.monotonic() + VIDEO_WAIT_S
    while not browser.execute_script(ready):
        assert time.monotonic() < deadline, "a video's header never loaded"
        time.sleep(0.2)
    assert all(w > 0 for w in browser.execute_script(
        "return Array.from(document.querySelectorAll('video')).map(v => v.videoWidth)"))


def test_the_numbers_shown_are_the_campaigns_and_the_sweeps(results, browser):
    from selenium.webdriver.common.by import By

    _open(browser, results["page"])
    saved = results["campaign"]
    sec = browser.find_element(By.ID, "s0")
    shown = {e.get_attribute("data-stat"): e.text for e in sec.find_elements(By.CSS_SELECTOR, "table.summary [data-stat]")}
    lo, hi = saved["wilson95"]
    assert int(shown["trials"]) == saved["trials"] and int(shown["successes"]) == saved["successes"]
    assert shown["success_rate"] == f"{100 * saved['success_rate']:.1f} %"
    assert shown["wilson95"] == f"{100 * lo:.1f}-{100 * hi:.1f} %"
    rows = browser.find_elements(By.CSS_SELECTOR, "#s1 table.points tr")[1:]
    assert len(rows) == 4
    for i, row in enumerate(rows):
        trials = [r for r in results["sweep"] if r["point"] == i]
        assert int(row.find_element(By.CSS_SELECTOR, "[data-stat=successes]").text) == sum(r["captured"] for r in trials)


def test_a_failed_trial_shows_its_conditions_its_command_and_a_true_replay(results, browser):
    from selenium.webdriver.common.by import By

    _open(browser, results["page"])
    failed = [r for r in results["campaign"]["runs"] if not r["captured"]]
    for r in failed:
        sec = browser.find_element(By.ID, f"s0-seed-{r['seed']}")
        cells = [td.text for td in sec.find_elements(By.CSS_SELECTOR, "table.conditions td")]
        assert cells[0::2] == list(r["conditions"]) and len(cells) == 2 * len(r["conditions"])
        assert sec.find_element(By.CSS_SELECTOR, "code.replay").text == \
            f"aircatch run {results['file']} --seed {r['seed']} --camera model"
        flagged = sec.find_elements(By.CSS_SELECTOR, "[data-check=mismatch]")
        assert bool(flagged) == (r["seed"] == results["altered"]), r["seed"]
        if not flagged:
            assert sec.find_element(By.CSS_SELECTOR, "p.ok").text == "Replayed: it ended as the record says."
    # The sweep's replays fly its points' scenario files to the same ends, and drew what the page says.
    for sec in browser.find_elements(By.CSS_SELECTOR, "#s1 section.trial"):
        assert sec.find_elements(By.CSS_SELECTOR, "p.ok"), sec.get_attribute("id")
        replay = Path(results["page"].parent, "b-sweep", "trials", sec.get_attribute("id")[3:], "summary.json")
        drawn = json.loads(replay.read_text())["conditions"]
        assert [td.text for td in sec.find_elements(By.CSS_SELECTOR, "table.conditions td")][0::2] == list(drawn)


def test_a_missing_figure_is_caught(results, browser, tmp_path):
    """The checks above can fail: a page whose figure is gone shows an error and an empty image."""
    import shutil

    copy = tmp_path / "page"
    shutil.copytree(results["page"].parent, copy)
    (copy / "a-campaign" / "fig-causes.png").unlink()
    severe = _open(browser, copy / "index.html")
    assert any("fig-causes.png" in e["message"] for e in severe)
    assert ("a-campaign/fig-causes.png", 0) in [tuple(i) for i in _images(browser)]
