"""The EHA's motion limits that the encoder and the controller both check readings against.

The rod's top speed is the pump's full flow without leakage over the actuator's area:
4000 rpm (the Mavilor MA-30's maximum, 10 V x 400 rpm/V at the SMT-BD1) x D_p / A
(thesis section 3.1 and nomenclature), about 0.140 m/s.
"""

from __future__ import annotations

import math

MOTOR_SPEED_LIMIT_RPM = 4000.0
"""Maximum speed of the Mavilor MA-30 motor (thesis section 3.1)."""
PUMP_DISPLACEMENT = 1.6925e-7
"""Pump volumetric displacement ``D_p`` in m^3/rad (thesis nomenclature)."""
ACTUATOR_AREA = 5.05e-4
"""Actuator pressure area ``A`` in m^2 (thesis nomenclature)."""
MAX_ACTUATOR_SPEED = MOTOR_SPEED_LIMIT_RPM * 2 * math.pi / 60 * PUMP_DISPLACEMENT / ACTUATOR_AREA
"""Rod speed at full pump flow without leakage, about 0.140 m/s."""
SCALE_RESOLUTION = 50e-9
"""One count of the upgraded linear scale [m] (thesis section 3.2)."""
PLAUSIBLE_SPEED_MARGIN = 2.0
"""Factor on ``MAX_ACTUATOR_SPEED`` before a change of position counts as implausible: a
spring-loaded load outruns the pump while its oil column decompresses (docs/controller.md)."""
MAX_PLAUSIBLE_SPEED = PLAUSIBLE_SPEED_MARGIN * MAX_ACTUATOR_SPEED
"""Load speed beyond which a change between two readings is a fault, about 0.28 m/s."""

__all__ = [
    'ACTUATOR_AREA', 'MAX_ACTUATOR_SPEED', 'MAX_PLAUSIBLE_SPEED', 'MOTOR_SPEED_LIMIT_RPM',
    'PLAUSIBLE_SPEED_MARGIN', 'PUMP_DISPLACEMENT', 'SCALE_RESOLUTION',
]
