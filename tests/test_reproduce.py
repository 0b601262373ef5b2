"""`aircatch reproduce`: the report sets each experiment beside the paper's hardware result and
states what the tracker is worth, from the campaigns it saved."""

import json

import pytest

from aircatch.experiments.reproduce import PAPER, reproduce


@pytest.mark.slow
def test_reproduce_writes_the_report_from_its_campaigns(tmp_path):
    rep = reproduce(trials=1, render_trials=0, workers=1, out=tmp_path, progress=False, ablation_trials=1)
    text = (tmp_path / "report.md").read_text()
    for name, (k, n) in PAPER.items():
        saved = json.loads((tmp_path / f"{name}-model" / "campaign.json").read_text())
        assert saved["trials"] == 1
        row = next(line for line in text.splitlines() if line.startswith(f"| {name} |"))
        assert f"| {k}/{n} |" in row and f"| {saved['successes']}/1 (" in row
    far = json.loads((tmp_path / "collaborative_far-no-tracker-model" / "campaign.json").read_text())
    assert f"Grabber alone: {far['successes']}/{far['trials']}" in text
    assert rep.ablation is not None and rep.ablation.scenario.endswith("-no-tracker")
