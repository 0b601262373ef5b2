"""When MuJoCo's collision detection can be skipped because it cannot find a contact.

Collision detection is about a third of a physics step of this world, and for most of a mission
every body flies metres from every other and from the ground.  The gate bounds each free-flying
subtree (a UAV with its arm and basket, the target with its rod, the ball) by a sphere about its
root that holds every collidable geom in any configuration of its joints, and lets a control
period run without collision detection only while no two spheres that could touch (nor a sphere
and a static geom) come within reach of each other over that period.  Skipping is then exact:
detection would have found no contact, so the physics is the same to the bit.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from aircatch.world.clearance import Clearance

# Added to every clearance (m): covers the displacement from acceleration within one control
# period (0.5 a dt^2 is 5 mm at 100 m/s^2 over 10 ms), soft joint limits overshooting their range,
# and MuJoCo's contact margins (zero in this world's model; added below if not).
_SLACK_M = 0.05


class ContactGate:
    """Is a contact possible within the next ``horizon_s``?  Built once for a model.

    ``possible`` is True whenever the model has something the bounds do not cover (explicit
    contact pairs, a subtree whose bodies can touch each other, an unlimited slide joint, a
    joint outside a free-jointed subtree), so such a model simply never skips detection.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, horizon_s: float) -> None:
        m = model
        self.horizon_s = horizon_s
        slack = _SLACK_M + 2.0 * float(m.geom_margin.max(initial=0.0))
        root = np.arange(m.nbody)
        for b in range(1, m.nbody):
            while m.body_parentid[root[b]] != 0:
                root[b] = m.body_parentid[root[b]]
        collidable = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
        # Movers: the subtrees hanging from the world; each must have a free joint at its root.
        roots = sorted({int(root[m.geom_bodyid[g]]) for g in collidable} - {0})
        exact = m.npair == 0 and all(
            m.body_jntnum[r] == 1 and m.jnt_type[m.body_jntadr[r]] == mujoco.mjtJoint.mjJNT_FREE
            for r in roots)
        # None: the model has something the bounds do not cover, and detection is never skipped.
        self._clearance: Clearance | None = None
        if not exact:
            return
        reach = {r: 0.0 for r in roots}
        for g in collidable:
            b = int(m.geom_bodyid[g])
            if b == 0:
                continue
            r = int(root[b])
            d = float(np.linalg.norm(m.geom_pos[g])) + float(m.geom_rbound[g])
            while b != r:
                d += float(np.linalg.norm(m.body_pos[b])) + self._joint_slack(m, b)
                b = int(m.body_parentid[b])
            reach[r] = max(reach[r], d)
        exact = all(math.isfinite(x) for x in reach.values())
        index = {r: i for i, r in enumerate(roots)}
        pairs = set()
        statics: set[int] = set()
        for i, g1 in enumerate(collidable):
            for g2 in collidable[i + 1:]:
                if not self._may_collide(m, g1, g2):
                    continue
                r1, r2 = int(root[m.geom_bodyid[g1]]), int(root[m.geom_bodyid[g2]])
                if r1 == r2:
                    # Two parts of one subtree that can touch: its sphere says nothing of that.
                    exact = False
                elif r1 == 0 or r2 == 0:
                    statics.add(g1 if r1 == 0 else g2)
                else:
                    pairs.add((min(index[r1], index[r2]), max(index[r1], index[r2])))
        if not exact:
            return
        # Static geoms, each with the movers that may touch it: planes as (normal, offset), the
        # rest as bounding spheres (centre, radius), in world coordinates.
        planes, plane_movers, spheres, sphere_movers = [], [], [], []
        for g in sorted(statics):
            movers = sorted({index[int(root[m.geom_bodyid[o]])] for o in collidable
                             if root[m.geom_bodyid[o]] != 0 and self._may_collide(m, g, o)})
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                n = data.geom_xmat[g].reshape(3, 3)[:, 2].tolist()
                plane_movers += [(len(planes), i) for i in movers]
                planes.append((*n, float(np.dot(n, data.geom_xpos[g]))))
            else:
                sphere_movers += [(len(spheres), i) for i in movers]
                spheres.append((*data.geom_xpos[g].tolist(), float(m.geom_rbound[g])))
        # A free joint's qpos starts with the root's position, its qvel with its world velocity.
        self._clearance = Clearance(
            data.qpos, data.qvel, np.array([m.jnt_qposadr[m.body_jntadr[r]] for r in roots], dtype=np.intc),
            np.array([m.jnt_dofadr[m.body_jntadr[r]] for r in roots], dtype=np.intc),
            np.array([reach[r] for r in roots], dtype=float), _rows(sorted(pairs), 2, np.intc),
            _rows(planes, 4, float), _rows(plane_movers, 2, np.intc), _rows(spheres, 4, float),
            _rows(sphere_movers, 2, np.intc), horizon_s, slack)

    @staticmethod
    def _joint_slack(m: mujoco.MjModel, b: int) -> float:
        """How far the joints of body ``b`` can move its origin from where the model puts it."""
        slack = 0.0
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            t = int(m.jnt_type[j])
            if t == mujoco.mjtJoint.mjJNT_SLIDE:
                slack += float(np.abs(m.jnt_range[j]).max()) if m.jnt_limited[j] else math.inf
            elif t in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_BALL):
                # Turning about an anchor off the origin moves the origin by at most twice that.
                slack += 2.0 * float(np.linalg.norm(m.jnt_pos[j]))
            else:
                slack = math.inf
        return slack

    @staticmethod
    def _may_collide(m: mujoco.MjModel, g1: int, g2: int) -> bool:
        """MuJoCo's filters, applied no more strictly than MuJoCo does."""
        b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
        if b1 == b2:
            return False
        if not (m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1]):
            return False
        lo, hi = min(b1, b2), max(b1, b2)
        if ((lo << 16) + hi) in m.exclude_signature:
            return False
        filter_parent = not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
        return not (filter_parent and m.body_parentid[hi] == lo and lo != 0)

    def possible(self) -> bool:
        """Could collision detection find a contact at any time in the next horizon?"""
        return self._clearance is None or self._clearance.possible()


def _rows(rows: list, width: int, dtype) -> np.ndarray:
    """``rows`` as a C-contiguous (k, width) array, (0, width) when empty."""
    return np.array(rows, dtype=dtype).reshape(len(rows), width)
