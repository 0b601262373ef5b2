"""The look round a landing spot with the downward rangefinder: the path it flies and what it
does with an object it sees."""

import math

import numpy as np
import pytest

from aircatch.config.models import LandingCheckConfig
from aircatch.mission.landing_survey import LandingSurvey

DT = 0.05


def _fly(survey, height_at=lambda p: 0.0, limit_s=60.0):
    """Fly the survey's commands exactly from the centre over ground with objects of
    ``height_at(p)`` (m) on it; the positions and commands."""
    p, t, ps, cmds = survey.centre.copy(), survey.t0, [], []
    while t < survey.t0 + limit_s:
        survey.note(p, height_at(p) > 0.5)
        v = survey.velocity(t, p)
        if v is None:
            return np.array(ps), np.array(cmds)
        p = p + v * DT
        t += DT
        ps.append(p)
        cmds.append(v)
    raise AssertionError("the survey did not end")


@pytest.mark.parametrize("accel", [0.5, 1.5])
def test_the_survey_flies_round_the_footprint_within_the_braking_and_stops_over_its_centre(accel):
    cfg = LandingCheckConfig()
    s = LandingSurvey(cfg, np.array([3.0, -2.0, 6.0]), math.radians(30.0), 10.0, accel, DT, np.zeros(3))
    ps, cmds = _fly(s)
    off = ps[:, :2] - s.centre[:2]
    r = np.hypot(off[:, 0], off[:, 1])
    assert r.max() == pytest.approx(cfg.survey_radius_m, abs=0.1)
    # Round the whole spot: every direction passed at about the radius.
    bearings = np.degrees(np.arctan2(off[:, 1], off[:, 0]))[r > 0.7 * cfg.survey_radius_m]
    assert np.all(np.histogram(bearings, bins=12, range=(-180, 180))[0] > 0)
    # The command changes by at most the braking per step, and the speed round the circle
    # keeps the centripetal acceleration within it.
    assert np.max(np.linalg.norm(np.diff(cmds, axis=0), axis=1)) <= accel * DT + 1e-9
    assert np.max(np.linalg.norm(cmds, axis=1)) ** 2 / cfg.survey_radius_m <= accel * 0.6
    # Back over the centre, its last command one step of braking from a stop.
    assert np.hypot(*off[-1]) < 0.15 and np.linalg.norm(cmds[-1]) <= accel * DT + 1e-9


def test_an_object_seen_cuts_the_survey_short_and_brings_the_vehicle_back_over_the_centre():
    """A roof's edge 0.5 m to the left of the spot."""
    cfg = LandingCheckConfig()
    s = LandingSurvey(cfg, np.zeros(3), 0.0, 0.0, 0.5, DT, np.zeros(3))
    full = LandingSurvey(cfg, np.zeros(3), 0.0, 0.0, 0.5, DT, np.zeros(3))
    ps, _ = _fly(s, height_at=lambda p: 3.15 if p[1] > 0.5 else 0.0)
    assert s.objects and all(q[1] > 0.5 for q in s.objects)
    assert np.hypot(*ps[-1][:2]) < 0.15
    assert len(ps) < len(_fly(full)[0]) and not full.objects
