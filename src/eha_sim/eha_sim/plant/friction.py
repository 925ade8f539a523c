"""Stick-slip friction for the plant's fixed-step integrator (thesis Fig. 2.10, appendix D 7).

One implicit (Moreau) step for the new velocity, so a body at rest holds against any force up
to its breakaway at every step size; the Stribeck curve; the pre-sliding contact spring; the
sliding speed under velocity strengthening. Derivation: ``docs/plant-model.md``.
"""

from __future__ import annotations

import math

from numba import njit

EXP_UNDERFLOW = 746.0
"""``math.exp(-x)`` is exactly 0.0 in float64 from here on."""


@njit(cache=True)
def stribeck_weight(ratio: float) -> float:
    """Return ``exp(-ratio^2)``, the Stribeck curve's weight at ``ratio = speed / v_s``.

    Skips the exponential where it is exactly 0.0 (``ratio > 27.3``): same value, cheaper
    for a load sliding fast.
    """
    square = ratio * ratio
    return math.exp(-square) if square < EXP_UNDERFLOW else 0.0


@njit(cache=True)
def stribeck_friction(speed: float, coulomb: float, static: float,
                      stribeck_velocity: float) -> float:
    """Return the kinetic friction level (N) at ``speed`` (m/s, >= 0).

    ``F_k = F_c + (F_s - F_c) exp(-(speed / v_s)^2)``: the breakaway force ``F_s`` at rest,
    decaying to the Coulomb level ``F_c`` above the Stribeck velocity ``v_s``.
    """
    return coulomb + (static - coulomb) * stribeck_weight(speed / stribeck_velocity)


@njit(cache=True)
def strengthened_velocity(velocity: float, den: float, force: float, scale: float) -> float:
    """Return the sliding velocity once the velocity-strengthening friction acts on it.

    ``velocity`` is the step's solution without it (``(drive -+ F_k) / den``); the
    strengthening ``force (1 - exp(-|v| / scale))`` against the motion is implicit in the
    new velocity: ``den u + force (1 - exp(-u / scale)) = den |velocity|`` for ``u = |v|``,
    solved by Newton's method from the tangent's root below it (the left side is concave,
    so the iterates rise monotonically to the root). A body at rest meets no such force.
    """
    target = den * abs(velocity)
    slope = force / scale
    speed = target / (den + slope)
    for _ in range(50):
        decay = math.exp(-speed / scale)
        step = (target - den * speed - force * (1.0 - decay)) / (den + slope * decay)
        speed += step
        if step <= 1e-12 * speed:
            break
    return math.copysign(speed, velocity)


@njit(cache=True)
def set_valued_friction(drive: float, den: float, velocity: float, stuck: bool,
                        breakaway: float, kinetic: float) -> tuple[float, bool]:
    """Return the new velocity and whether the body rests after one implicit step.

    ``drive`` is ``m v / h + F`` (N), ``den`` is ``m / h + d`` (N s/m), ``velocity`` the
    old velocity, ``stuck`` whether the body rested during the last step, ``breakaway`` the
    static friction bound and ``kinetic`` the sliding friction level (both N, >= 0).
    """
    if stuck:
        if abs(drive) <= breakaway:
            return 0.0, True
        return (drive - math.copysign(kinetic, drive)) / den, False
    if velocity > 0.0:
        sign = 1.0
    elif velocity < 0.0:
        sign = -1.0
    else:
        sign = 0.0
    new_velocity = (drive - sign * kinetic) / den
    if new_velocity * sign > 0.0:
        return new_velocity, False
    if abs(drive) <= breakaway:
        return 0.0, True
    return (drive - math.copysign(kinetic, drive)) / den, False


@njit(cache=True)
def presliding_friction(drive: float, den: float, deflection: float, h: float,
                        stiffness: float, damping: float, breakaway: float,
                        kinetic: float) -> tuple[float, bool]:
    """Return the new velocity and whether the body still holds, held by its contacts.

    Pre-sliding (elasto-plastic) counterpart of :func:`set_valued_friction`: the body
    is held by the contacts' spring ``-stiffness (x - a) - damping v`` about its anchor
    ``a`` (``deflection = x - a``, m), implicit in the new velocity, until the spring
    force at the new position exceeds ``breakaway``; then it slides against ``kinetic``
    along the deflection. ``drive`` and ``den`` as for :func:`set_valued_friction`.
    """
    new_velocity = (drive - stiffness * deflection) / (den + h * stiffness + damping)
    spring = stiffness * (deflection + h * new_velocity)
    if abs(spring) <= breakaway:
        return new_velocity, True
    return (drive - math.copysign(kinetic, spring)) / den, False
