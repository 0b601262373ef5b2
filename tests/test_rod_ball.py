"""The rod and ball under the target drone: pendulum period and decay, and the release force."""

import math

import numpy as np
import pytest

from aircatch.experiments.simulation import Simulation
from aircatch.messages import EventKind

G = 9.81


def _model_period(rod) -> float:
    """Slow mode of the linearised double pendulum: a uniform rod on a pivot, and the ball
    hanging from the rod's tip by a point at its surface (free to turn, as the attachment is)."""
    L, r, mr, mb = rod.rod_length_m, rod.ball_diameter_m / 2, rod.rod_mass_kg, rod.ball_mass_kg
    M = np.array([[mr * L * L / 3 + mb * L * L, mb * L * r], [mb * L * r, mb * r * r + 0.4 * mb * r * r]])
    K = np.array([[(mr * L / 2 + mb * L) * G, 0.0], [0.0, mb * G * r]])
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return 2 * math.pi / math.sqrt(w2.min())


def test_swing_has_the_compound_pendulum_period_and_decays(make_scenario):
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [0.0, 0.0, 8.0]},
                               "rod": {"initial_swing_deg": [0.0, 4.0]}},
                       uavs=[{"name": "grabber", "start_m": [-20.0, 0.0, 0.0]}])
    sim = Simulation(sc)
    angle = []
    sim.run_for(30.0, lambda s: angle.append((s.t, s.world.rod_angles()[1])))
    t, a = np.array(angle).T
    up = t[1:][(a[:-1] < 0) & (a[1:] >= 0)]
    period = float(np.diff(up).mean())
    assert period == pytest.approx(_model_period(sc.target.rod), rel=0.03)
    first, last = np.abs(a[t < 3]).max(), np.abs(a[t > 27]).max()
    assert last < 0.6 * first
    assert sim.world.ball_attached


def _pull_down(make_scenario, pull_n: float) -> Simulation:
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [0.0, 0.0, 8.0]},
                               "rod": {"detach_force_n": 3.0}},
                       uavs=[{"name": "grabber", "start_m": [-20.0, 0.0, 0.0]}])
    sim = Simulation(sc)
    sim.run_for(1.0)
    # Ramp the pull slowly so no dynamic overshoot adds to it.
    for k in range(1, 101):
        sim.world.set_external_force("ball", (0.0, 0.0, -pull_n * k / 100))
        sim.run_for(0.02)
    sim.run_for(2.0)
    return sim


def test_pull_just_below_detach_force_leaves_ball_on(make_scenario):
    weight = 0.06 * G
    sim = _pull_down(make_scenario, 3.0 - weight - 0.1)
    assert sim.world.ball_attached
    assert sim.world.attachment_force() == pytest.approx(2.9, abs=0.05)
    assert not [e for e in sim.world.events if e.kind == EventKind.BALL_RELEASED]


def test_pull_just_above_detach_force_releases_ball(make_scenario):
    weight = 0.06 * G
    sim = _pull_down(make_scenario, 3.0 - weight + 0.1)
    assert not sim.world.ball_attached
    released = [e for e in sim.world.events if e.kind == EventKind.BALL_RELEASED]
    assert len(released) == 1
    assert 3.0 < released[0].value < 3.15
    # Once off, the ball falls away from the rod.
    assert sim.world.ball_position()[2] < sim.world.rod_pivot()[2] - 1.5 - 0.5
