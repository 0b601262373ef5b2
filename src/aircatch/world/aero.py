"""Aerodynamic drag of the bodies of the world, from their velocity relative to the air.

MuJoCo's own fluid model takes one uniform wind for the whole scene; each body here sees its own
turbulence stream, so drag is computed here and applied as an external force.
"""

from __future__ import annotations

import math

RHO_AIR = 1.225  # kg/m^3, ISA sea level


def sphere_drag(v_rel, cd: float, diameter: float) -> tuple[float, float, float]:
    """F = -1/2 rho Cd A |v| v on a sphere (N, world frame) for air-relative velocity v_rel."""
    k = 0.5 * RHO_AIR * cd * math.pi * diameter * diameter / 4
    s = math.sqrt(v_rel[0] ** 2 + v_rel[1] ** 2 + v_rel[2] ** 2)
    return (-k * s * v_rel[0], -k * s * v_rel[1], -k * s * v_rel[2])


def rod_drag(v_rel, axis, cd: float, diameter: float, length: float) -> tuple[float, float, float]:
    """Cross-flow drag of a cylinder: only the velocity component normal to its axis counts."""
    along = v_rel[0] * axis[0] + v_rel[1] * axis[1] + v_rel[2] * axis[2]
    n = (v_rel[0] - along * axis[0], v_rel[1] - along * axis[1], v_rel[2] - along * axis[2])
    k = 0.5 * RHO_AIR * cd * diameter * length
    s = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    return (-k * s * n[0], -k * s * n[1], -k * s * n[2])


def body_drag(v_rel_W, R, coeff) -> tuple[float, float, float]:
    """Quadratic drag of an airframe with per-axis coefficients ``coeff`` = 1/2 rho Cd A in its
    body frame (N s^2/m^2).  ``R`` is R_WB row-major; returns the world-frame force."""
    # v_B = R^T v_W
    vb = [R[0] * v_rel_W[0] + R[3] * v_rel_W[1] + R[6] * v_rel_W[2],
          R[1] * v_rel_W[0] + R[4] * v_rel_W[1] + R[7] * v_rel_W[2],
          R[2] * v_rel_W[0] + R[5] * v_rel_W[1] + R[8] * v_rel_W[2]]
    fb = [-coeff[i] * abs(vb[i]) * vb[i] for i in range(3)]
    return (R[0] * fb[0] + R[1] * fb[1] + R[2] * fb[2],
            R[3] * fb[0] + R[4] * fb[1] + R[5] * fb[2],
            R[6] * fb[0] + R[7] * fb[1] + R[8] * fb[2])
