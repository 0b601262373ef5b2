"""Where trials run: in process, a local process pool, or Ray; the same results from each."""

from __future__ import annotations

import sys

import pytest

from aircatch.cli import main
from aircatch.config import load_scenario
from aircatch.errors import AircatchError
from aircatch.experiments.campaign import run_campaign
from aircatch.experiments.sweep import with_fields
from aircatch.experiments.trial_pool import RayBackend, run_trials


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_every_job_runs_once_whatever_the_pool(workers):
    out = []
    run_trials(_square, range(9), workers, out.append)
    assert sorted(out) == [x * x for x in range(9)]


def test_a_trial_that_raises_ends_the_run_with_its_error():
    def boom(x):
        raise ValueError(f"trial {x}")

    with pytest.raises(ValueError, match="trial 0"):
        run_trials(boom, range(3), 1, lambda r: None)


def test_ray_asked_for_without_ray_installed_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(AircatchError, match=r"pip install 'aircatch\[cluster\]'"):
        run_trials(_square, range(2), 2, lambda r: None, RayBackend())


def test_an_address_without_the_ray_backend_is_refused(capsys):
    assert main(["campaign", "static", "--trials", "1", "--address", "auto"]) == 2
    assert "--backend ray" in capsys.readouterr().err


@pytest.mark.slow
def test_a_campaign_on_a_local_ray_cluster_is_the_process_pools_trial_for_trial():
    pytest.importorskip("ray")
    sc = with_fields(load_scenario("static"), {"sim.duration_s": 25.0})
    pool = run_campaign(sc, 4, workers=2)
    ray = run_campaign(sc, 4, workers=2, ray=RayBackend())
    strip = lambda runs: [{k: v for k, v in r.items() if k != "wall_s"} for r in runs]  # noqa: E731
    assert strip(ray.runs) == strip(pool.runs)
    assert [r["seed"] for r in ray.runs] == [0, 1, 2, 3]
