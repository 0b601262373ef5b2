"""Scenario configuration: typed models (pydantic) with the paper's values as defaults, and the
packaged scenario files."""

from aircatch.config.loader import available_scenarios, load_scenario, scenario_path
from aircatch.config.models import Scenario

__all__ = ["Scenario", "available_scenarios", "load_scenario", "scenario_path"]
