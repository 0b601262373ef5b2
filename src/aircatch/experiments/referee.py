"""The referee: the rules of a run, judged on the world's ground truth.

The world reports physical facts (which part of what touched which, where everything is); the
referee decides what they mean.  Its rules:

* collision: the target drone (any part of it) touching one of our UAVs (any part, the basket
  included); the rod touching a UAV's airframe (body, arms, propellers, legs), for the rod
  sliding into the basket's top slot is the design; the ball, before it has been caught,
  touching a UAV's airframe (in the ring and basket it is where it should be); two of our UAVs
  touching;
* separation failure: two of our airborne UAVs closer than ``min_separation_m`` centre to centre;
* the ball fell: off its rod, in no basket and down on the ground, where nothing can catch it.

A run ends at the first collision or separation failure (its *foul*), and the verdict
(:class:`Cause`) combines the referee's findings with what the grabber reports of its attempts.
"""

from __future__ import annotations

import enum
import itertools
import math

from aircatch.config.models import AirframeConfig, RefereeConfig
from aircatch.messages import Event, EventKind, Part, Touch
from aircatch.mission.grabber import GrabberOutcome
from aircatch.world.world import World


class Cause(enum.Enum):
    """Why a mission ended."""

    CAPTURED = "captured"
    LOST = "ball_lost_from_view"
    MISSED = "missed_in_terminal_phase"
    DROPPED = "dropped_after_grab"
    COLLISION = "collision"
    # Two of our UAVs came closer than the referee's minimum separation.
    SEPARATION = "separation"
    # The ball came off its rod and fell before any run-in at it.
    KNOCKED = "knocked_off_before_an_attempt"
    TIMEOUT = "time_out"
    # The run itself failed (physics diverged, a broken part): a clear outcome, not a crash.
    ERROR = "error"


_OURS = (Part.AIRFRAME, Part.MANIPULATOR)


def span_radius(af: AirframeConfig) -> float:
    """Radius of a quadrotor with its propellers (m): a rotor's arm plus its propeller."""
    return af.arm_length_m + af.prop_radius_m


class Referee:
    """Watches one world.  Call :meth:`observe` after every world step: contacts are judged
    from the world's reports whenever it is called, distances only where it is.

    Attributes
    ----------
    verdicts : list of Event
        The collisions (``COLLISION``, with the contact) and separation failures
        (``SEPARATION``, the distance in ``value``), in time order.
    min_clearance_m : float
        Closest any of our UAVs came to the target drone, span to span (m): the distance of their
        centres less the radii of both with their propellers.
    min_separation_m : float or None
        Closest two of our airborne UAVs came, centre to centre (m); None while no two have been
        in the air together.
    """

    def __init__(self, world: World, cfg: RefereeConfig) -> None:
        self.world = world
        self.cfg = cfg
        sc = world.scenario
        self._radius = {u.name: span_radius(u.airframe) for u in sc.uavs}
        self._target_radius = span_radius(sc.target.airframe)
        self._baskets = [n for n in world.uav_names if world.has_arm(n)]
        self._pairs = list(itertools.combinations(world.uav_names, 2))
        self._judged = 0
        # Pairs closer than the minimum now: a failure is called once as a pair comes too close.
        self._too_close: set[tuple[str, str]] = set()
        self._caught = False
        # Pairs of parts that have collided: a strike is called once, not at every bounce.
        self._struck: set[frozenset[tuple[str, Part]]] = set()
        self.verdicts: list[Event] = []
        self.min_clearance_m = math.inf
        self.min_separation_m: float | None = None

    # ------------------------------------------------------------------------------ watching
    def observe(self) -> None:
        """Judge what the world reported and where everything is after its last step."""
        w = self.world
        events = w.events
        while self._judged < len(events):
            e = events[self._judged]
            self._judged += 1
            if e.kind == EventKind.CONTACT:
                self._judge_contact(e)
        # After the contacts: a ball that enters the basket in this step was not yet caught
        # when it touched anything on its way in.
        if not self._caught and not w.ball_attached:
            self._caught = self.ball_in_a_basket()
        self._watch_distances()

    def _judge_contact(self, e: Event) -> None:
        a, b = e.contact
        why = collision(a, b, self._caught)
        pair = frozenset(((a.body, a.part), (b.body, b.part)))
        if why is not None and pair not in self._struck:
            self._struck.add(pair)
            self.verdicts.append(Event(e.t, EventKind.COLLISION, e.subject, why, contact=e.contact))

    def _watch_distances(self) -> None:
        w = self.world
        p = {n: w.body_state(n).p for n in w.uav_names}
        tp = w.body_state(w.target_name).p
        for n, pn in p.items():
            c = math.dist(pn, tp) - self._radius[n] - self._target_radius
            if c < self.min_clearance_m:
                self.min_clearance_m = c
        for a, b in self._pairs:
            if not (w.airborne(a) and w.airborne(b)):
                self._too_close.discard((a, b))
                continue
            d = math.dist(p[a], p[b])
            if self.min_separation_m is None or d < self.min_separation_m:
                self.min_separation_m = d
            if d >= self.cfg.min_separation_m:
                self._too_close.discard((a, b))
            elif (a, b) not in self._too_close:
                self._too_close.add((a, b))
                self.verdicts.append(Event(
                    w.t, EventKind.SEPARATION, a,
                    f"{a} and {b} {d:.2f} m apart, less than {self.cfg.min_separation_m:g} m", d))

    # ------------------------------------------------------------------------------ findings
    @property
    def foul(self) -> Event | None:
        """The first collision or separation failure, which ends the run; None if none."""
        return self.verdicts[0] if self.verdicts else None

    def ball_in_a_basket(self) -> bool:
        """The ball is off its rod and lies in one of our baskets."""
        return any(self.world.ball_in_basket(n) for n in self._baskets)

    def ball_fell(self) -> bool:
        """The ball is off its rod, in no basket, and down on the ground (its centre lower than
        its diameter): nothing can catch it any more."""
        w = self.world
        if w.ball_attached or self.ball_in_a_basket():
            return False
        return bool(w.ball_position()[2] < w.scenario.target.rod.ball_diameter_m)

    def verdict(self, outcome: GrabberOutcome | None, attempts: int, error: str | None = None) -> Cause:
        """Why the run ended, given the grabber's own account (its outcome and number of run-ins)
        and the error that broke the run, if one did."""
        foul = self.foul
        if error is not None:
            return Cause.ERROR
        if foul is not None:
            return Cause.COLLISION if foul.kind == EventKind.COLLISION else Cause.SEPARATION
        if self.ball_fell():
            # Knocked off the rod but not caught (or caught and lost again).
            if outcome == GrabberOutcome.CAPTURED:
                return Cause.DROPPED
            return Cause.MISSED if attempts else Cause.KNOCKED
        if outcome == GrabberOutcome.CAPTURED:
            return Cause.CAPTURED if self.ball_in_a_basket() else Cause.DROPPED
        if outcome is None:
            return Cause.TIMEOUT
        return Cause(outcome.value)


def collision(a: Touch, b: Touch, ball_caught: bool) -> str | None:
    """What makes the contact of ``a`` and ``b`` a collision, or None if it is none (the rod in
    the basket's slot, the ball in the basket, anything on the ground, the target's things on a
    static object).  Our UAVs touching a static object of the scene (a decoy's pole, a box, a
    roof) is a crash, whichever part: a grabber that lined up on the ball on a pole ran its ring
    into the pole, and one whose legs caught a roof sat on it for the rest of the run
    (``collaborative_decoys`` trials 42 and 52 ended as "ball lost from view").
    ``ball_caught``: the ball has lain in a basket (after that, it touching a UAV is handling)."""
    ours = [x for x in (a, b) if x.part in _OURS]
    if len(ours) == 2:
        return f"{a} struck {b}"
    if not ours:
        return None
    us, other = ours[0], (b if ours[0] is a else a)
    hit = (other.part in (Part.DRONE, Part.OBJECT)
           or (other.part == Part.ROD and us.part == Part.AIRFRAME)
           or (other.part == Part.BALL and us.part == Part.AIRFRAME and not ball_caught))
    return f"{other} struck {us}" if hit else None
