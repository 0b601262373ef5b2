"""Mass properties of our UAVs with their manipulator, shared by the world model (where the
battery goes) and the autopilot (the inertia its rate loop is tuned for)."""

from __future__ import annotations

from aircatch.config.models import UavConfig

# Inertia of the rack and basket about their own centre of mass (kg m^2), a carbon tube and a
# light ring: small next to the parallel-axis terms, which dominate.
ARM_OWN_INERTIA = (0.002, 0.01, 0.01)


def frame_com(u: UavConfig) -> tuple[float, float, float]:
    """Centre of mass of the frame without the arm (m, body).  The battery sits aft so that the
    whole vehicle balances with the arm at mid-stroke, as a real build must: otherwise the arm's
    moment would eat the rear rotors' thrust margin."""
    m = u.manipulator
    if m is None:
        return (0.0, 0.0, 0.0)
    frame_mass = u.airframe.mass_kg - m.mass_kg
    return (-m.mass_kg * arm_com(u)[0] / frame_mass, 0.0, -m.mass_kg * arm_com(u)[2] / frame_mass)


def arm_com(u: UavConfig) -> tuple[float, float, float]:
    """Centre of mass of the arm at mid-stroke (m, body)."""
    m = u.manipulator
    return (m.mount_m[0] + m.retracted_length_m + m.stroke_m / 2, m.mount_m[1], m.mount_m[2])


def vehicle_inertia(u: UavConfig) -> tuple[float, float, float]:
    """Principal inertia of the whole vehicle about its centre of mass with the arm at
    mid-stroke (kg m^2): the frame's, plus the parallel-axis terms of the aft battery offset and
    of the arm."""
    Ixx, Iyy, Izz = u.airframe.inertia_kgm2
    m = u.manipulator
    if m is None:
        return (Ixx, Iyy, Izz)
    mf = u.airframe.mass_kg - m.mass_kg
    fx, _, fz = frame_com(u)
    ax, _, az = arm_com(u)
    ox, oy, oz = ARM_OWN_INERTIA
    return (Ixx + mf * fz * fz + m.mass_kg * az * az + ox,
            Iyy + mf * (fx * fx + fz * fz) + m.mass_kg * (ax * ax + az * az) + oy,
            Izz + mf * fx * fx + m.mass_kg * ax * ax + oz)
