"""The schema of every message the network comms carry: each field's type, shape, finiteness and
plausible range, checked by the receiving bus before anything uses the message (and by the
sending bus, so that a UAV does not put on the link what its peers would drop).

What the consumers assume, and so what the schema guarantees:

* ``BallPerception.ingest_report`` and ``BallWorldFilter.update`` take ``p_W``, ``v_W`` as (3,)
  and ``cov_p`` as a (3, 3) measurement covariance: a scalar or a 1x1 would break the Kalman
  update, a covariance that is not symmetric positive definite makes its innovation singular or
  its gain nonsense, a huge ``p_W`` (1e308) poisons the filter for good;
* ``PeerTable`` predicts ``p_W + v_W * age``: both finite and bounded;
* the tracker reads ``GrabReport.grabbed`` as a bool, the runner logs ``OperatorAbort.reason``;
* every time ``t`` is compared with the receiver's clock and every ``seq`` with the last one.

A decoded message holds Python floats, bools, short strings, ints and float ndarrays of the
exact shapes above, nothing else.  JSON's ``Infinity``/``NaN`` tokens and numbers that overflow a
float (``1e400``, ``10**400`` written out) are malformed, as are wrong types (``"abc"``, ``null``,
``true`` for a number) and unknown or missing fields.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Callable

import numpy as np

from aircatch.errors import CommsError
from aircatch.messages import (AbortAck, BallReport, GrabReport, Hello, OperatorAbort, PeerState,
                               PeerStatus)

# Positions (m, world frame, each axis): ten times the largest arena the scenarios fly in (100 m
# by 60 m by 20 m, the default arena); a UAV or ball further out is a corrupt message, not a
# measurement.
POSITION_LIMIT_M = 1000.0
# Velocities (m/s, each axis): above any multirotor's top speed (racing quadcopters reach some
# 50 m/s; the target and our UAVs fly a few m/s).
SPEED_LIMIT_MPS = 60.0
# The eigenvalues of a reported position covariance (m^2).  Below 1 mm standard deviation no
# camera locates a ball at metres' range, and a report claiming it would override every other
# measurement in the filter; above the position limit it says nothing.
MIN_POSITION_VARIANCE_M2 = 1e-6
MAX_POSITION_VARIANCE_M2 = POSITION_LIMIT_M ** 2
# A covariance off symmetry by more than this (relative to its largest entry) is not one; below
# it, rounding in the sender's filter, and the bus symmetrises it.
SYMMETRY_TOLERANCE = 1e-6
# Mission times (s since a runner started, each side's own clock): some 11 days, far beyond any
# run (a scenario's duration plus a minute).
MISSION_TIME_LIMIT_S = 1e6
# Sequence numbers: what a signed 64-bit integer holds, so any implementation of a peer can.
SEQ_LIMIT = 2 ** 63 - 1
# Names: the scenario's UAV names (a letter, then letters, digits or underscores), and short.
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
MAX_NAME_LEN = 32
# A mission or safety state's name (``track_ball``, ``aborted``).
STATE_PATTERN = re.compile(r"[a-z_]*")
# An abort's reason, shown to the pilot and logged: a sentence.
MAX_REASON_LEN = 200


class SchemaError(CommsError):
    """A message or datagram field does not fit the schema; the message names the field."""


# ------------------------------------------------------------------------------ field kinds
def number(x: object, limit: float, what: str) -> float:
    """A finite int or float (not a bool) with |x| <= limit, as a float."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise SchemaError(f"{what}: a number is needed, got {type(x).__name__}")
    try:
        f = float(x)
    except OverflowError:
        raise SchemaError(f"{what}: out of range") from None
    if not math.isfinite(f) or abs(f) > limit:
        raise SchemaError(f"{what}: {f!r} is not finite or beyond {limit:g}")
    return f


def integer(x: object, lo: int, hi: int, what: str) -> int:
    """An int (not a bool, not a float) in [lo, hi]."""
    if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
        raise SchemaError(f"{what}: an integer in [{lo}, {hi}] is needed")
    return x


def _time(x: object, what: str) -> float:
    return number(x, MISSION_TIME_LIMIT_S, what)


def _seq(x: object, what: str) -> int:
    return integer(x, 0, SEQ_LIMIT, what)


def _flag(x: object, what: str) -> bool:
    if not isinstance(x, bool):
        raise SchemaError(f"{what}: true or false is needed")
    return x


def _text(pattern: re.Pattern | None, max_len: int) -> Callable[[object, str], str]:
    def check(x: object, what: str) -> str:
        # Printable only: a reason is logged and shown, and a newline in it would forge log lines.
        if not isinstance(x, str) or len(x) > max_len or not x.isprintable() or \
                (pattern is not None and not pattern.fullmatch(x)):
            raise SchemaError(f"{what}: a printable string of at most {max_len} characters"
                              + (f" matching {pattern.pattern}" if pattern is not None else "") + " is needed")
        return x
    return check


name = _text(NAME_PATTERN, MAX_NAME_LEN)


def _vector(limit: float) -> Callable[[object, str], np.ndarray]:
    def check(x: object, what: str) -> np.ndarray:
        # Checked element by element rather than with np.asarray: a ragged or deeply nested list
        # must be an error here, not a numpy object array or a RecursionError further on.
        if not isinstance(x, list) or len(x) != 3:
            raise SchemaError(f"{what}: a list of 3 numbers is needed")
        return np.array([number(v, limit, f"{what}[{i}]") for i, v in enumerate(x)])
    return check


def _covariance(x: object, what: str) -> np.ndarray:
    if not isinstance(x, list) or len(x) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in x):
        raise SchemaError(f"{what}: a 3x3 list of lists is needed")
    c = np.array([[number(v, MAX_POSITION_VARIANCE_M2, f"{what}[{i}][{j}]") for j, v in enumerate(r)]
                  for i, r in enumerate(x)])
    if np.abs(c - c.T).max() > SYMMETRY_TOLERANCE * np.abs(c).max():
        raise SchemaError(f"{what}: not symmetric")
    c = 0.5 * (c + c.T)
    ev = np.linalg.eigvalsh(c)
    if ev.min() < MIN_POSITION_VARIANCE_M2 or ev.max() > MAX_POSITION_VARIANCE_M2:
        raise SchemaError(f"{what}: eigenvalues {ev.min():.3g}..{ev.max():.3g} m^2 outside "
                          f"[{MIN_POSITION_VARIANCE_M2:g}, {MAX_POSITION_VARIANCE_M2:g}]")
    return c


_position = _vector(POSITION_LIMIT_M)
_velocity = _vector(SPEED_LIMIT_MPS)
_state = _text(STATE_PATTERN, MAX_NAME_LEN)

SCHEMA: dict[type, dict[str, Callable[[object, str], object]]] = {
    BallReport: {"t": _time, "sender": name, "p_W": _position, "v_W": _velocity, "cov_p": _covariance,
                 "seq": _seq},
    GrabReport: {"t": _time, "sender": name, "grabbed": _flag, "seq": _seq},
    PeerState: {"t": _time, "sender": name, "p_W": _position, "v_W": _velocity, "right_of_way": _flag,
                "seq": _seq},
    PeerStatus: {"t": _time, "sender": name, "state": _state, "armed": _flag},
    OperatorAbort: {"t": _time, "sender": name, "reason": _text(None, MAX_REASON_LEN)},
    AbortAck: {"t": _time, "sender": name, "state": _state},
    Hello: {"t": _time, "sender": name},
}
MESSAGE_TYPES: dict[str, type] = {c.__name__: c for c in SCHEMA}


# -------------------------------------------------------------------------- encode / decode
def _plain(x: object) -> object:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def decode_message(type_name: object, body: object) -> object:
    """The typed message of a type name and its JSON fields; :class:`SchemaError` naming the
    field when anything does not fit."""
    cls = MESSAGE_TYPES.get(type_name) if isinstance(type_name, str) else None
    if cls is None:
        raise SchemaError(f"unknown message type {type_name!r}")
    fields = SCHEMA[cls]
    if not isinstance(body, dict) or set(body) != set(fields):
        got = sorted(map(str, body)) if isinstance(body, dict) else type(body).__name__
        raise SchemaError(f"{cls.__name__}: fields {got} != {sorted(fields)}")
    return cls(**{k: check(body[k], f"{cls.__name__}.{k}") for k, check in fields.items()})


def encode_message(msg: object) -> tuple[str, dict]:
    """(type name, JSON fields) of a typed message, checked against the schema as a receiver
    will check it (:class:`SchemaError` where it does not fit)."""
    name_ = type(msg).__name__
    if MESSAGE_TYPES.get(name_) is not type(msg):
        raise CommsError(f"{name_} is not a message the network comms carry ({', '.join(MESSAGE_TYPES)})")
    body = {f.name: _plain(getattr(msg, f.name)) for f in dataclasses.fields(msg)}
    decode_message(name_, body)
    return name_, body
