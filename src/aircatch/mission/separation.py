"""Keeping our UAVs apart: the separation guard every agent runs on its commands.

Each agent broadcasts its own state estimate (:class:`aircatch.messages.PeerState`); the guard
predicts where each peer is now (its last report moved on at its velocity over the report's age)
and filters our velocity command against each.  With n the unit vector from the peer to us (so
that v . n is how fast we open the distance), d the distance and d_g the guard distance:

    s = max(0, v_peer . n) if we give way to the peer, else 0
    v <- v + max(0, s - v . n - sqrt(a max(d - d_g, 0))) n   # close no faster than we can brake
    v <- v + min(k (d_g - d), v_push_max) u        if d < d_g  # u: away, level, plus up for the higher

The closing speed is held under a braking curve rather than cut at one distance: the autopilot
needs more than a second (its jerk limit and velocity loop) to stop from the guidance's 3 m/s,
and a command that drops to zero at the guard distance is followed metres late.  A UAV still
accelerating towards the peer at a gains a^2 / 2j more before its jerk-limited shaping (jerk j)
can turn that into braking: that much more closing counts against the curve, s above gaining it.

Right of way: a UAV that keeps its course (the grabber in its terminal phase, where a sidestep
would miss the ball) is not filtered against a peer that gives way, and that peer takes the whole
closing speed on itself; where both or neither have it, each takes its own.  The push is level,
and the higher of the two also climbs: the ground is below, and the tracker's band is the higher.

Pure math on the agent's own estimate and its peers' messages, never the simulator's truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aircatch.config.models import SeparationConfig
from aircatch.messages import PeerState

_UP = np.array([0.0, 0.0, 1.0])
# Below this a distance counts as none (m): two estimates at the same point give no direction.
_COINCIDENT_M = 1e-6


@dataclass(frozen=True)
class PeerPrediction:
    """Where a peer is believed to be at a time: ``p_W`` (m) and ``v_W`` (m/s), world frame."""

    name: str
    p_W: np.ndarray
    v_W: np.ndarray
    right_of_way: bool


class PeerTable:
    """The latest state report of each peer, and where each is predicted to be."""

    def __init__(self, cfg: SeparationConfig) -> None:
        self.cfg = cfg
        self._latest: dict[str, PeerState] = {}

    def ingest(self, msg: PeerState) -> None:
        """Keep a report unless a newer one of its sender is already held (the link reorders)."""
        held = self._latest.get(msg.sender)
        if held is None or msg.t > held.t:
            self._latest[msg.sender] = msg

    def predictions(self, t: float) -> list[PeerPrediction]:
        """Every peer with a report younger than ``stale_s``, moved on to time ``t``:
        p = p_report + v_report (t - t_report)."""
        out = []
        for name, m in self._latest.items():
            age = t - m.t
            if age <= self.cfg.stale_s:
                out.append(PeerPrediction(name, m.p_W + m.v_W * max(age, 0.0), m.v_W, m.right_of_way))
        return out


def allowed_closing(d: float, cfg: SeparationConfig) -> float:
    """Fastest a UAV may close on a peer at distance ``d`` (m): sqrt(a (d - d_guard)) (m/s),
    none inside the guard distance.  Two UAVs head-on, each held to it, each brake at a
    (braking_decel_mps2) and come to rest at the guard distance."""
    return math.sqrt(cfg.braking_decel_mps2 * max(d - cfg.guard_distance_m, 0.0))


def guard_velocity(v_W: np.ndarray, p_W: np.ndarray, peers: list[PeerPrediction],
                   cfg: SeparationConfig, right_of_way: bool, level_only: bool = False,
                   a_W: np.ndarray | None = None, jerk_mps3: float = math.inf) -> np.ndarray:
    """The velocity command ``v_W`` (3,) (m/s, world) of a UAV at ``p_W`` (3,) (m), filtered
    against ``peers`` (see the module's equations); the command itself where no peer calls for
    a change.  A peer that gives way to us while we keep our course is left to do so.  With
    ``level_only`` distances, directions and closing speeds are the horizontal ones and there is
    no push: the closing is held under the braking curve in the horizontal plane only, for a
    thing whose neighbourhood has its own way out (the ball, with its rod and drone above and
    the ground below: a push away and up, or the braking along a line to a ball estimated above
    or below, sent a grabber towards the one or into the other; ``collaborative_decoys`` trial
    42, a ball estimated 2 m above and coming down at 3 m/s, and the grabber sent down into the
    ground at 1.5 m/s).

    ``a_W`` is the UAV's own acceleration (m/s^2, world) and ``jerk_mps3`` its autopilot's jerk
    limit: accelerating towards a peer, the closing still to come, a^2 / 2j, counts against the
    curve (``moving`` trial 135: a transit accelerating at 4 m/s^2 onto the ball ran 2.5 m/s
    past the guard's command and knocked it off).

    Peers are handled one after another: with two UAVs, as here, the result is exact; with more,
    the push from one may close a little on another.
    """
    v = np.array(v_W, dtype=float)
    for q in peers:
        if right_of_way and not q.right_of_way:
            continue
        r = p_W - q.p_W
        if level_only:
            r[2] = 0.0
        d = float(np.linalg.norm(r))
        n = r / d if d > _COINCIDENT_M else _UP
        # Giving way to a peer that keeps its course: its closing speed is ours to take.
        gives_way = q.right_of_way and not right_of_way
        peer_closing = max(0.0, float(q.v_W @ n)) if gives_way else 0.0
        towards = 0.0 if a_W is None else max(0.0, -float(a_W @ n))
        excess = peer_closing - float(v @ n) + towards * towards / (2.0 * jerk_mps3) - allowed_closing(d, cfg)
        if excess > 0.0:
            v += excess * n
        if level_only or d >= cfg.guard_distance_m:
            continue
        away = np.array([n[0], n[1], 0.0])
        h = float(np.linalg.norm(away))
        away = away / h if h > _COINCIDENT_M else np.zeros(3)
        if p_W[2] >= q.p_W[2]:
            away = away + _UP
            away /= float(np.linalg.norm(away))
        v += min(cfg.push_gain_1ps * (cfg.guard_distance_m - d), cfg.max_push_mps) * away
    return v


# Below this horizontal speed (m/s) the target is taken as hovering: its track is a point.
_TARGET_STILL_MPS = 0.2
# Below this distance (m) an offset has no direction.
_NO_OFFSET_M = 1e-6


def landing_escape(p_W: np.ndarray, yaw: float, peers_p_W: list[np.ndarray], peer_clearance_m: float,
                   track: tuple[np.ndarray, np.ndarray] | None, track_clearance_m: float,
                   ground_below: bool = True, objects_W: list[np.ndarray] = (),
                   object_clearance_m: float = 0.0) -> np.ndarray | None:
    """Unit level direction (world, (3,)) for a UAV at ``p_W`` heading ``yaw`` to move in before
    it descends, or None when its column is clear: no peer (positions ``peers_p_W``) within
    ``peer_clearance_m`` of it horizontally, ``track`` (the target's position and velocity, m and
    m/s, world) at least ``track_clearance_m`` to the side (from the point, for a target that
    hovers), ``ground_below`` (the rangefinder sees the ground, not a roof or a box the descent
    would come down on) and no point where the rangefinder saw an object (``objects_W``) within
    ``object_clearance_m``.  Straight over an obstacle any way out will do: backwards, away
    from the ball."""
    back = -np.array([math.cos(yaw), math.sin(yaw)])
    away, blocked = np.zeros(2), not ground_below
    offsets = [(p_W[:2] - q[:2], peer_clearance_m) for q in peers_p_W]
    offsets += [(p_W[:2] - q[:2], object_clearance_m) for q in objects_W]
    if track is not None:
        p0, v = track
        off = p_W[:2] - p0[:2]
        speed = math.hypot(v[0], v[1])
        if speed >= _TARGET_STILL_MPS:
            along = v[:2] / speed
            off = off - (off @ along) * along
        offsets.append((off, track_clearance_m))
    for off, clearance in offsets:
        h = math.hypot(off[0], off[1])
        if h < clearance:
            blocked = True
            away += off / h if h > _NO_OFFSET_M else back
    if not blocked:
        return None
    n = math.hypot(away[0], away[1])
    away = away / n if n > _NO_OFFSET_M else back
    return np.array([away[0], away[1], 0.0])
