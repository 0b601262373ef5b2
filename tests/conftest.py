"""Shared fixtures: small scenarios built in code, so each test states the world it needs."""

from __future__ import annotations

import copy
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest  # noqa: E402

from aircatch.config.loader import parse_scenario  # noqa: E402
from aircatch.config.models import Scenario  # noqa: E402

CALM = {"mean_speed_mps": 0.0, "turbulence": {"enabled": False}, "gusts": {"enabled": False}}


def scenario(**overrides) -> Scenario:
    """A one-grabber world in calm air with the target hovering far away; keys override."""
    base = {
        "name": "test",
        "wind": copy.deepcopy(CALM),
        "target": {"pattern": {"type": "hover", "center_m": [30.0, 0.0, 8.0]}},
        "uavs": [{"name": "grabber", "role": "grabber", "start_m": [0.0, 0.0, 0.0],
                  "manipulator": {},
                  "cameras": [{"name": "grabber_body", "position_m": [0.1, 0.0, 0.2]},
                              {"name": "grabber_ee", "mount": "end_effector", "pitch_up_deg": -12.0}]}],
    }
    base.update(overrides)
    return parse_scenario(base)


@pytest.fixture
def make_scenario():
    return scenario
