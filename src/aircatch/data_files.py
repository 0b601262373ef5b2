"""Reading the YAML and JSON files aircatch is handed: scenarios, fly configs, a data set's
``dataset.json``, model sidecars and camera model parameters.

Whatever such a file holds (another encoding, a syntax error, nesting thousands of levels deep, an
alias bomb, a device that never ends), the reader returns plain data or raises one error of the
caller's kind, in one line that names the file and what is wrong with it.  Checking the data
against its schema is the caller's job.
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from aircatch.errors import AircatchError

#: Most bytes read from one file: fifty times the largest file aircatch reads (the packaged camera
#: model fit, 21 kB); more is not one of its files, and ``/dev/zero`` would never end.
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of lists and mappings: the deepest file aircatch reads (a scenario: uavs, a UAV,
#: its cameras, a camera, its position) is under ten levels.  Python's parsers recurse per level
#: and stop at about a thousand with a RecursionError; a YAML alias to its own parent never ends.
MAX_DEPTH = 32
#: Most values (numbers, strings, lists, mappings) in one file, YAML aliases counted each time
#: they are used: a "billion laughs" file of a few lines expands to billions, and each is checked.
MAX_VALUES = 100_000


def read_yaml(path: str | Path, what: str, error: type[AircatchError]) -> object:
    """The data of a YAML file (``what`` names it in errors, e.g. "scenario").

    Raises
    ------
    error
        If the file cannot be read, is not UTF-8, is not valid YAML, or is too large or deep.
    """
    text = _read_text(Path(path), what, error)
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise error(f"cannot read {what} {path}: not valid YAML ({where}{e.problem or e.context})") from None
    except yaml.YAMLError as e:
        raise error(f"cannot read {what} {path}: not valid YAML ({_one_line(str(e))})") from None
    except RecursionError:
        raise error(f"cannot read {what} {path}: nested deeper than {MAX_DEPTH} levels") from None
    _check_shape(data, Path(path), what, error)
    return data


def read_json(path: str | Path, what: str, error: type[AircatchError]) -> object:
    """The data of a JSON file (``what`` names it in errors, e.g. "model sidecar").

    Raises
    ------
    error
        If the file cannot be read, is not UTF-8, is not valid JSON, or is too large or deep.
    """
    text = _read_text(Path(path), what, error)
    try:
        data = json.loads(text)
    except ValueError as e:
        raise error(f"cannot read {what} {path}: not valid JSON ({e})") from None
    except RecursionError:
        raise error(f"cannot read {what} {path}: nested deeper than {MAX_DEPTH} levels") from None
    _check_shape(data, Path(path), what, error)
    return data


def _read_text(path: Path, what: str, error: type[AircatchError]) -> str:
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise error(f"cannot read {what} {path}: {e.strerror or e}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"cannot read {what} {path}: larger than {MAX_FILE_BYTES} bytes")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"cannot read {what} {path}: not UTF-8 text ({e.reason} at byte {e.start})") from None


def _check_shape(data: object, path: Path, what: str, error: type[AircatchError]) -> None:
    """Depth and size of the parsed data, walked without recursion (a cycle ends at MAX_DEPTH)."""
    stack = [(data, 1)]
    n = 0
    while stack:
        node, depth = stack.pop()
        n += 1
        if n > MAX_VALUES:
            raise error(f"cannot read {what} {path}: more than {MAX_VALUES} values")
        if isinstance(node, dict | list):
            if depth > MAX_DEPTH:
                raise error(f"cannot read {what} {path}: nested deeper than {MAX_DEPTH} levels")
            children = node.values() if isinstance(node, dict) else node
            stack.extend((c, depth + 1) for c in children)


def _one_line(s: str) -> str:
    return " ".join(s.split())
