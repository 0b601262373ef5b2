"""Loading scenario files: packaged names or paths, with errors that name the field."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from aircatch.config.models import Scenario
from aircatch.data_files import read_yaml
from aircatch.errors import ScenarioError

_PACKAGE_DIR = "scenarios"

_M = TypeVar("_M", bound=BaseModel)


def available_scenarios() -> dict[str, str]:
    """Packaged scenario names mapped to their one-line descriptions."""
    out: dict[str, str] = {}
    for entry in sorted(resources.files("aircatch.config").joinpath(_PACKAGE_DIR).iterdir(),
                        key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            data = read_yaml(Path(str(entry)), "scenario", ScenarioError)
            out[entry.name[:-5]] = str(data.get("description", "")).strip().splitlines()[0] if data.get("description") else ""
    return out


def scenario_path(name_or_path: str | Path) -> Path:
    """A packaged scenario's file by name, or the given path if it is a file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise ScenarioError(f"scenario file not found: {p}")
        return p
    packaged = resources.files("aircatch.config").joinpath(_PACKAGE_DIR, f"{name_or_path}.yaml")
    if not packaged.is_file():
        raise ScenarioError(
            f"unknown scenario {str(name_or_path)!r}; packaged ones: {', '.join(available_scenarios())}")
    return Path(str(packaged))


def format_validation_error(err: ValidationError, whole: str = "(scenario)") -> str:
    """Every error of a validation on one line, each naming its field (``whole`` where an error
    is about the file as a whole, a cross-field check)."""
    errors = err.errors()
    lines = []
    for e in errors:
        # A list whose items failed also reports itself too short (pydantic counts the valid
        # ones): the items' errors say it.
        if e["type"] == "too_short" and any(o["loc"][:len(e["loc"])] == e["loc"] and o is not e for o in errors):
            continue
        loc = ".".join(str(x) for x in e["loc"]) or whole
        lines.append(f"field {loc}: {e['msg']}")
    return "; ".join(lines)


def with_changes(model: _M, **changes: object) -> _M:
    """``model`` with some fields changed, validated again as a whole.  Pydantic's
    ``model_copy(update=...)`` takes new values unchecked, so a sweep's wind speed, a command
    line's override or a drawn decoy place could build a config that no file could (a NaN, two
    objects of one name, a speed beyond the vehicle's); this refuses it by field, like a file.
    The unchanged fields are validated models already and are taken as they are."""
    try:
        return type(model).model_validate({**dict(model), **changes})
    except ValidationError as e:
        raise ScenarioError(f"{type(model).__name__}: {format_validation_error(e, '(whole)')}") from None


def parse_scenario(data: object, source: str = "<data>") -> Scenario:
    """Validate an already-parsed mapping."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping of keys, got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        raise ScenarioError(f"{source}: {format_validation_error(e)}") from None


def load_scenario(name_or_path: str | Path, seed: int | None = None) -> Scenario:
    """Load and validate a scenario; ``seed`` overrides the file's seed."""
    path = scenario_path(name_or_path)
    data = read_yaml(path, "scenario", ScenarioError)
    if isinstance(data, dict):
        data.setdefault("name", path.stem)
        if seed is not None:
            data["seed"] = seed  # validated as the file's own
    return parse_scenario(data, str(path))
