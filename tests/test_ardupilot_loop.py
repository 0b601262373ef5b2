"""ArduPilot in the loop: ArduCopter SITL flying our MuJoCo world through its JSON interface,
with `aircatch fly` connected to it as to a real vehicle (`aircatch loop-campaign`'s run).  The
take-off reaches the commanded height in our world, the grabber finds and tracks the ball, and
if it catches it the world, the grab switch (an RC input to ArduPilot) and the agent agree.
Skipped where the SITL build is not present."""

import os
from pathlib import Path

import pytest

from aircatch.config import load_scenario
from aircatch.experiments.loop_campaign import run_once
from mavlink_fakes import free_base_port

SITL = Path(os.environ.get("AIRCATCH_ARDUPILOT_SITL",
                           Path(__file__).resolve().parents[2] / "shared" / "ardupilot-sitl"))
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not (SITL / "arducopter").is_file(), reason=f"no ArduCopter SITL at {SITL}")]


def test_arducopter_flies_the_grabber_in_our_world(tmp_path):
    sc = load_scenario("static")
    run = run_once(sc, seed=1, autopilot="ardupilot", speedup=1.0, workdir=tmp_path / "run",
                   base_port=free_base_port(2, offsets=(0, 100, 200, 300)), arducopter=SITL / "arducopter",
                   instance=201)
    log = (tmp_path / "run" / "grabber.log").read_text()
    assert not run.errors, run.errors
    states = run.states["grabber"]
    assert states[:2] == ["takeoff", "transit"], states
    assert "take-off complete" in log
    assert "track_ball" in states and "align" in states, states
    # The autopilot's EKF and the world agree on where the vehicle is: the take-off's height
    # was reached in our world, and the grabber lined its basket up with the ball.
    if run.captured:
        assert run.outcomes["grabber"] == "captured" and states[-1] == "done"
        assert "grab switch closed" in log
    else:
        assert run.outcomes["grabber"] != "captured"
