"""Nonlinear EHA plant: speed loop, pump, two-chamber hydraulics, load with stick-slip friction.

:class:`PlantParameters` holds every parameter (defaults and sources: ``config/plant.yaml``);
:class:`Plant` advances the numba-compiled fixed-step kernel in control ticks and returns the
ISC3N count. Equations, mechanisms and integration: ``docs/plant-model.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from numba import njit

from eha_sim.plant.friction import (
    presliding_friction,
    set_valued_friction,
    strengthened_velocity,
    stribeck_friction,
    stribeck_weight,
)

if TYPE_CHECKING:
    from collections.abc import Mapping

RPM_PER_VOLT = 400.0
"""SMT-BD1 speed scaling, rpm per volt of the equivalent analog input (architecture)."""

ENCODER_MODULUS = 1 << 32
"""The ISC3N counter is 32 bits wide (appendix A)."""

MAX_FORCE_PULSES = 16
"""Number of hammer pulses that can be scheduled at once."""

SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[2] / 'config'
"""``config/`` of the source tree (absent in an installed package)."""


def config_path(name: str) -> Path:
    """Return eha_sim's ``config/<name>``: the source tree's if present, else share/'s."""
    source = SOURCE_CONFIG_DIR / name
    if source.exists():
        return source
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory('eha_sim')) / 'config' / name
    except PackageNotFoundError:
        return source


DEFAULT_CONFIG = config_path('plant.yaml')
"""The package's ``config/plant.yaml`` (the defaults, with their sources)."""
CALIBRATED_CONFIG = config_path('plant_calibrated.yaml')
"""``config/plant_calibrated.yaml``, written by ``calibrate``: the simulator's default."""


def default_parameters() -> PlantParameters:
    """Return the simulator's default plant: the calibrated set, else ``plant.yaml``."""
    return PlantParameters.from_yaml(
        CALIBRATED_CONFIG if CALIBRATED_CONFIG.exists() else DEFAULT_CONFIG)

INPUT_MODES = ('digital', 'analog')


@dataclass(frozen=True)
class PlantParameters:
    """Parameters of the nonlinear plant (SI; sources in ``config/plant.yaml``)."""

    area: float = 5.05e-4
    """Actuator pressure area ``A`` (m^2), Table 2.1."""
    mass: float = 20.0
    """Load mass ``M`` (kg), Table 2.1."""
    viscous_friction: float = 760.0
    """Viscous friction coefficient ``B`` (N s/m), Table 2.1."""
    bulk_modulus: float = 2.1e8
    """Effective bulk modulus ``beta_e`` (Pa), Table 2.1."""
    volume: float = 6.1e-5
    """Volume ``V0`` of each chamber with its pipe at mid-stroke (m^3), Table 2.1."""
    pump_displacement: float = 1.6925e-7
    """Pump displacement ``Dp`` (m^3/rad), Table 2.1."""
    cross_port_leakage: float = 1.5e-13
    """Pump cross-port leakage ``xi`` (m^3/s/Pa), Table 2.1."""
    leakage: float = 2e-15
    """Actuator leakage ``L`` of each chamber to the drain (m^3/s/Pa), Table 2.1."""
    stroke: float = 0.12
    """Stroke between the end stops at 0 and ``stroke`` (m), section 7.1 (12 cm)."""
    accumulator_pressure: float = 0.48e6
    """Make-up (minimum chamber) and drain pressure (Pa), appendix D: 0.28-0.69 MPa."""
    initial_pressure: float = 2.0e6
    """Pressure of both chambers at reset (Pa), engineering guess."""
    relief_pressure: float = 10e6
    """Crossover relief valve setting on ``|p1 - p2|`` (Pa), engineering guess."""
    motor_gain: float = 40.55
    """Motor gain ``kappa_v``, the DC gain of ``G_V`` (rad/s/V), Table 2.1."""
    gv_numerator_s: float = 0.2779
    """``s`` coefficient ``b1`` of the numerator of ``G_V`` (rad/V), appendix E Eq. 1."""
    gv_denominator_s2: float = 5.780e-5
    """``s^2`` coefficient ``a2`` of the denominator of ``G_V`` (s^2), appendix E Eq. 1."""
    gv_denominator_s: float = 1.061e-2
    """``s`` coefficient ``a1`` of the denominator of ``G_V`` (s), appendix E Eq. 1."""
    max_motor_speed_rpm: float = 4000.0
    """Demand limit (rpm), section 3.1 (Mavilor MA-30, +-4000 rpm = +-10 V)."""
    motor_deadband: float = 0.0
    """Input deadband of the motor speed loop (V)."""
    motor_low_speed_voltage: float = 0.0
    """Input ``u_l`` (V) below which the speed loop's gain rolls off, ``u u^2/(u^2 + u_l^2)``.

    Appendix E: the DC gain falls as the input approaches 0 V; a soft roll-off makes the
    last microns of a step creep instead of stopping dead (0 = off)."""
    motor_static_friction: float = 0.0
    """Motor+pump breakaway, as the demand step (V) that frees the motor from rest."""
    motor_coulomb_friction: float = 0.0
    """Motor+pump sliding friction, in the same units as ``motor_static_friction`` (V)."""
    motor_pressure_breakaway: float = 0.0
    """Rise of the motor+pump breakaway per pascal of ``|p1 - p2|`` (V/Pa): a stopped gear
    pump's pressure-loaded gear faces and bearings (starting torque below running)."""
    pump_tooth_count: int = 12
    """Tooth openings to the outlet per pump revolution ``z``, engineering guess."""
    pump_flow_ripple: float = 0.0
    """Amplitude ``r`` of the kinematic flow ripple (fraction of mean flow), guess."""
    tooth_dip_compliance: float = 2.834e-15
    """Volume lost per tooth opening per pascal of ``p_out - p_in`` (m^3/Pa), section 6.2."""
    pump_rest_slip: float = 0.0
    """Slip coefficient (m^3/s/Pa) the pump adds to ``cross_port_leakage`` with its shafts at
    rest on their journal bearings; it falls as ``1 / (1 + (omega / w_l)^2)`` (0 = off)."""
    pump_lift_speed: float = 1.0
    """Shaft speed ``w_l`` (rad/s) at which the bearings' hydrodynamic lift halves
    ``pump_rest_slip``."""
    turbulent_slip_fraction: float = 0.0
    """Fraction of the cross-port leakage at ``turbulent_slip_reference`` that is turbulent
    (``~ sqrt(dp)``), the total there kept; the rest stays laminar (0 = all laminar, off)."""
    turbulent_slip_reference: float = 5.54e5
    """Pressure difference (Pa) at which ``cross_port_leakage`` gives the whole slip."""
    turbulent_slip_transition: float = 1e4
    """Pressure difference ``p_t`` (Pa) below which the turbulent part turns laminar."""
    coulomb_friction: float = 5.0
    """Coulomb (sliding) friction of rails and seals ``F_c`` (N), engineering guess."""
    static_friction: float = 8.0
    """Mean breakaway force ``F_s`` (N), engineering guess."""
    stribeck_velocity: float = 1e-3
    """Stribeck velocity ``v_s`` of the decay from ``F_s`` to ``F_c`` (m/s), guess."""
    friction_memory_time: float = 0.0
    """Ageing time ``tau_f`` (s) of the frictional memory: rising breakaway with dwell time,
    slip memory over ``stribeck_velocity * tau_f``; 0 = memoryless Stribeck friction."""
    reversal_contact_state: float = 0.0
    """Contact state ``lambda_r`` in [0, 1] a load takes at least when it breaks away against
    its last sliding direction (needs ``friction_memory_time``; 0 = the memory is not
    directional)."""
    initial_contact_state: float = 1.0
    """Contact state ``lambda`` in [0, 1] of the load's friction when a run starts (needs
    ``friction_memory_time``): 1 = at rest long enough to have aged, lower = moved into place
    shortly before, ``1 - exp(-t / tau_f)`` after a rest ``t`` that followed a long move."""
    slip_weakening_force: float = 0.0
    """Drop ``dF`` (N) of the sliding friction below the holding friction within the first
    ``slip_weakening_distance`` of a slide from rest, back at once when the load sticks
    (needs ``friction_memory_time``; 0 = off)."""
    slip_weakening_distance: float = 1e-6
    """Slip distance ``D_w`` (m) over which a slide from rest loses ``slip_weakening_force``."""
    presliding_stiffness: float = 0.0
    """Contact stiffness ``k_p`` (N/m) of the pre-sliding regime: a load below breakaway
    deflects by ``F / k_p`` (critically damped); 0 = held rigidly."""
    quadratic_friction: float = 0.0
    """Coefficient of a ``v |v|`` friction term (N s^2/m^2), Fig. 2.10's parabola."""
    pressure_friction: float = 0.0
    """Seal friction added per newton of hydraulic force ``A |p1 - p2|`` (fraction)."""
    velocity_strengthening_force: float = 0.0
    """Friction ``F_v`` (N) the seals add as the load slides faster, ``F_v (1 - exp(-|v| /
    v_v))``: their viscoelastic (rubber) friction rising with sliding speed (0 = off)."""
    velocity_strengthening_speed: float = 2e-6
    """Sliding speed ``v_v`` (m/s) over which the seals' friction rises by ``1 - 1/e`` of
    ``velocity_strengthening_force``."""
    static_friction_spread_run: float = 0.1
    """Relative standard deviation of the breakaway force drawn per run."""
    static_friction_spread_event: float = 0.1
    """Relative standard deviation of the breakaway force drawn per sticking event."""
    spring_attached: bool = False
    """Whether the section 6.2 coil spring acts on the load."""
    spring_rate: float = 9880.0
    """Spring regression slope (N/m), section 6.2: 9.88 N/mm."""
    spring_offset: float = -11.4
    """Spring regression intercept (N), section 6.2."""
    spring_contact_position: float = 0.0
    """Position (m) where the spring's compression is zero; it pushes towards -x above."""
    bias_force: float = 0.0
    """Constant force of the pressurised bias chamber C3 (N, positive extends)."""
    initial_position: float = 0.06
    """Load position at reset (m), mid-stroke."""
    input_mode: str = 'digital'
    """``digital`` (RS232 speed word) or ``analog`` (+-10 V line with EMI noise)."""
    analog_noise_rms: float = 0.008
    """RMS of the EMI noise on the analog line (V), tuned to Fig. 6.1."""
    analog_noise_bandwidth: float = 500.0
    """Corner frequency of the first-order band-limited EMI noise (Hz), guess."""
    encoder_resolution: float = 50e-9
    """Encoder count size (m), section 3.2."""
    encoder_preset: int = 0
    """Counter value at ``x = 0`` (counts, 0 to 2^32 - 1)."""
    encoder_noise: float = 0.0
    """Read-head noise added before quantisation (RMS, fraction of a count)."""
    pressure_noise: float = 2e3
    """RMS noise of the differential pressure signal (Pa), guess."""
    pressure_resolution: float = 534.0
    """Step of the differential pressure signal (Pa): 16 bits over 0-350 bar; 0 = none."""
    speed_noise: float = 0.2
    """RMS noise of the motor speed signal (rad/s), guess."""
    time_step: float = 1e-4
    """Fixed integration step ``h`` (s)."""

    def __post_init__(self) -> None:
        """Validate types and physical ranges; raise ``ValueError`` naming the field."""
        for field in fields(self):
            value = getattr(self, field.name)
            kind = _FIELD_KINDS[field.name]
            if kind is bool:
                if not isinstance(value, bool):
                    raise ValueError(f'{field.name} must be true or false, got {value!r}')
            elif kind is str:
                if value not in INPUT_MODES:
                    raise ValueError(f'{field.name} must be one of {INPUT_MODES}, got {value!r}')
            elif kind is int:
                if isinstance(value, bool) or not isinstance(value, int | np.integer):
                    raise ValueError(f'{field.name} must be an integer, got {value!r}')
            elif isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f'{field.name} must be a number, got {value!r}')
            elif not math.isfinite(value):
                raise ValueError(f'{field.name} must be finite, got {value!r}')
        for name in _POSITIVE:
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive, got {getattr(self, name)!r}')
        for name in _NONNEGATIVE:
            if getattr(self, name) < 0:
                raise ValueError(f'{name} must not be negative, got {getattr(self, name)!r}')
        self._check_relations()

    def _check_relations(self) -> None:
        if self.static_friction < self.coulomb_friction:
            raise ValueError(f'static_friction ({self.static_friction}) must not be below '
                             f'coulomb_friction ({self.coulomb_friction})')
        if self.motor_static_friction < self.motor_coulomb_friction:
            raise ValueError(f'motor_static_friction ({self.motor_static_friction}) must not '
                             f'be below motor_coulomb_friction ({self.motor_coulomb_friction})')
        for name in ('static_friction_spread_run', 'static_friction_spread_event'):
            if getattr(self, name) >= 1:
                raise ValueError(f'{name} must be below 1 (relative spread), '
                                 f'got {getattr(self, name)!r}')
        for name in ('reversal_contact_state', 'initial_contact_state'):
            if getattr(self, name) > 1:
                raise ValueError(f'{name} must not exceed 1 (the aged contact), '
                                 f'got {getattr(self, name)!r}')
        if self.turbulent_slip_fraction > 1:
            raise ValueError(f'turbulent_slip_fraction must not exceed 1 (all of the slip), '
                             f'got {self.turbulent_slip_fraction!r}')
        if self.pump_flow_ripple >= 1:
            raise ValueError(f'pump_flow_ripple must be below 1 (the pump never reverses '
                             f'its flow), got {self.pump_flow_ripple!r}')
        if self.volume <= self.area * self.stroke / 2:
            raise ValueError(f'volume ({self.volume}) must exceed area * stroke / 2 '
                             f'({self.area * self.stroke / 2}) so that no chamber empties')
        if self.initial_pressure < self.accumulator_pressure:
            raise ValueError(f'initial_pressure ({self.initial_pressure}) must not be below '
                             f'accumulator_pressure ({self.accumulator_pressure})')
        if not 0 <= self.initial_position <= self.stroke:
            raise ValueError(f'initial_position must lie in [0, stroke={self.stroke}], '
                             f'got {self.initial_position!r}')
        if not 0 <= self.encoder_preset < ENCODER_MODULUS:
            raise ValueError(f'encoder_preset must lie in [0, 2^32), got {self.encoder_preset!r}')
        if self.time_step > 1e-3:
            raise ValueError(f'time_step must not exceed the 1 ms control tick, '
                             f'got {self.time_step!r}')

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PlantParameters:
        """Return parameters from a mapping of field names (missing ones take defaults)."""
        if not isinstance(values, dict):
            raise ValueError(f'plant parameters must be a mapping, got {type(values).__name__}')
        unknown = sorted(set(values) - set(_FIELD_KINDS))
        if unknown:
            raise ValueError(f'unknown plant parameter(s): {", ".join(map(str, unknown))}')
        converted = {}
        for name, value in values.items():
            if _FIELD_KINDS[name] is float and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            converted[name] = value
        return cls(**converted)

    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_CONFIG) -> PlantParameters:
        """Return parameters from a YAML file holding a flat mapping of field names.

        Raises:
            OSError: The file cannot be read.
            ValueError: It is not YAML, not a mapping, or holds an unknown name or bad value.

        """
        text = Path(path).read_text(encoding='utf-8')
        try:
            values = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f'line {mark.line + 1}, column {mark.column + 1}: ' if mark else ''
            problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
            msg = f'{path} is not valid YAML ({where}{problem})'
            raise ValueError(msg) from None
        try:
            return cls.from_mapping({} if values is None else values)
        except (TypeError, ValueError) as exc:
            msg = f'{path}: {exc}'
            raise ValueError(msg) from None

    def to_mapping(self) -> dict[str, Any]:
        """Return the parameters as a plain mapping (YAML-serialisable)."""
        out: dict[str, Any] = {}
        for field in fields(self):
            value = getattr(self, field.name)
            out[field.name] = _FIELD_KINDS[field.name](value)
        return out

    def to_yaml(self) -> str:
        """Return the parameters as YAML text (``from_yaml`` reads it back)."""
        return yaml.safe_dump(self.to_mapping(), sort_keys=False)


_FIELD_KINDS: dict[str, type] = {
    f.name: {'float': float, 'int': int, 'bool': bool, 'str': str}[f.type]  # type: ignore[index]
    for f in fields(PlantParameters)
}
_POSITIVE = ('area', 'mass', 'bulk_modulus', 'volume', 'pump_displacement', 'stroke',
             'accumulator_pressure', 'relief_pressure', 'motor_gain', 'gv_numerator_s',
             'gv_denominator_s2', 'gv_denominator_s', 'max_motor_speed_rpm', 'pump_tooth_count',
             'stribeck_velocity', 'slip_weakening_distance', 'analog_noise_bandwidth',
             'pump_lift_speed', 'turbulent_slip_reference', 'turbulent_slip_transition',
             'velocity_strengthening_speed',
             'encoder_resolution', 'time_step')
_NONNEGATIVE = ('viscous_friction', 'cross_port_leakage', 'leakage', 'motor_deadband',
                'motor_low_speed_voltage',
                'motor_static_friction', 'motor_coulomb_friction', 'motor_pressure_breakaway',
                'pump_flow_ripple', 'pump_rest_slip', 'turbulent_slip_fraction',
                'tooth_dip_compliance', 'coulomb_friction', 'static_friction',
                'friction_memory_time', 'reversal_contact_state', 'initial_contact_state',
                'presliding_stiffness', 'slip_weakening_force',
                'quadratic_friction', 'pressure_friction', 'velocity_strengthening_force',
                'static_friction_spread_run',
                'static_friction_spread_event', 'spring_rate', 'analog_noise_rms',
                'encoder_noise', 'pressure_noise', 'pressure_resolution', 'speed_noise')


@dataclass(frozen=True)
class PlantTruth:
    """True plant signals at one instant (SI)."""

    time: float
    """Simulated time since reset (s)."""
    position: float
    """Load position ``x`` (m)."""
    velocity: float
    """Load velocity (m/s)."""
    p1: float
    """Chamber 1 pressure (Pa)."""
    p2: float
    """Chamber 2 pressure (Pa)."""
    pressure_difference: float
    """``p1 - p2`` (Pa)."""
    pump_speed: float
    """Pump (= motor) speed ``omega_p`` (rad/s)."""
    friction_force: float
    """Total friction on the load in the last step, viscous included (N, along +x)."""
    external_force: float
    """User force + spring + hammer pulses + bias chamber (N, along +x)."""
    flow_disturbance: float
    """Flow disturbance ``Q_dis`` (m^3/s)."""


# Layout of the one float64 buffer handed to the kernel: state | parameters | pulses.
_S_TIME, _S_X, _S_V, _S_P1, _S_P2, _S_W, _S_INT, _S_THETA, _S_NOISE = range(9)
_S_STUCK, _S_MSTUCK, _S_BREAKAWAY, _S_BREAKAWAY_RUN, _S_FRICTION = range(9, 14)
_S_FORCE, _S_QDIS, _S_NPULSES, _S_TOOTH = range(14, 18)
_RNG_INPUT, _RNG_FRICTION, _RNG_SENSOR = 18, 26, 34
_RNG_SPARE = 6
"""Offset in each 8-slot random stream of the Box-Muller spare normal (7: its flag)."""
_S_CONTACT = 42
"""Contact state ``lambda`` of the frictional memory (1 = aged contact at rest)."""
_S_ANCHOR = 43
"""Anchor ``a`` (m) of the pre-sliding deflection while the load does not slide."""
_S_DIRECTION = 44
"""Sign of the load's last gross sliding (0 = none since reset)."""
_S_WEAKENING = 45
"""Slip-weakening state ``w`` (1 = holding strength, 0 = weakened by ``slip_weakening_force``)."""
_NS = 46

_P = _NS
(_P_H, _P_AREA, _P_MASS, _P_B, _P_BETA, _P_V0, _P_XMID, _P_STROKE, _P_DP, _P_XI, _P_L,
 _P_PACC, _P_PRELIEF, _P_KV, _P_A2, _P_TAUP, _P_TAUC, _P_UMAX, _P_DEADBAND, _P_MFS, _P_MFC,
 _P_TEETH, _P_RIPPLE, _P_CDIP, _P_FC, _P_FS, _P_VS, _P_CQ, _P_CPF, _P_SPREAD_RUN,
 _P_SPREAD_EVENT, _P_SPRING, _P_KSPRING, _P_FSPRING, _P_XSPRING, _P_FBIAS, _P_ANALOG,
 _P_NOISE_RMS, _P_NOISE_RATE, _P_NOISE_DECAY, _P_RES, _P_PRESET, _P_ENC_NOISE,
 _P_P_NOISE, _P_W_NOISE, _P_TEETH_PER_RAD, _P_ULOW, _P_TAUF, _P_KP,
 _P_CP, _P_LAMBDA_R, _P_MPB, _P_WEAK_F, _P_WEAK_D, _P_XI_REST, _P_W_LIFT, _P_VSF,
 _P_VSV, _P_XI_TURB, _P_P_TURB) = range(_P, _P + 60)
_NP = 60
_PULSES = _P + _NP
_BUF_SIZE = _PULSES + 3 * MAX_FORCE_PULSES

_STATE_NAMES = {
    'time': _S_TIME, 'position': _S_X, 'velocity': _S_V, 'p1': _S_P1, 'p2': _S_P2,
    'pump_speed': _S_W, 'speed_integral': _S_INT, 'pump_angle': _S_THETA,
    'input_noise': _S_NOISE, 'load_stuck': _S_STUCK, 'motor_stuck': _S_MSTUCK,
    'breakaway_force': _S_BREAKAWAY, 'external_force_setting': _S_FORCE,
    'flow_disturbance': _S_QDIS, 'contact_state': _S_CONTACT,
    'presliding_anchor': _S_ANCHOR, 'sliding_direction': _S_DIRECTION,
    'slip_weakening': _S_WEAKENING,
}

_TINY = 1e-30
"""Speeds below this (rad/s, m/s, rad) are zero: keeps decaying states out of subnormals."""

# MRG32k3a (L'Ecuyer 1999), exact in float64 arithmetic.
_M1 = 4294967087.0
_M2 = 4294944443.0
_NORM = 2.328306549295728e-10


@njit(cache=True)
def _uniform(buf: np.ndarray, k: int) -> float:
    p1 = 1403580.0 * buf[k + 1] - 810728.0 * buf[k]
    p1 -= math.floor(p1 / _M1) * _M1
    buf[k] = buf[k + 1]
    buf[k + 1] = buf[k + 2]
    buf[k + 2] = p1
    p2 = 527612.0 * buf[k + 5] - 1370589.0 * buf[k + 3]
    p2 -= math.floor(p2 / _M2) * _M2
    buf[k + 3] = buf[k + 4]
    buf[k + 4] = buf[k + 5]
    buf[k + 5] = p2
    if p1 <= p2:
        return (p1 - p2 + _M1) * _NORM
    return (p1 - p2) * _NORM


@njit(cache=True)
def _normal(buf: np.ndarray, k: int) -> float:
    if buf[k + _RNG_SPARE + 1] > 0.0:
        buf[k + _RNG_SPARE + 1] = 0.0
        return buf[k + _RNG_SPARE]
    radius = math.sqrt(-2.0 * math.log(_uniform(buf, k)))
    angle = 2.0 * math.pi * _uniform(buf, k)
    buf[k + _RNG_SPARE] = radius * math.sin(angle)
    buf[k + _RNG_SPARE + 1] = 1.0
    return radius * math.cos(angle)


@njit(cache=True)
def _draw_breakaway(buf: np.ndarray, mean: float, spread: float) -> float:
    value = mean
    if spread > 0.0:
        value = mean * (1.0 + spread * _normal(buf, _RNG_FRICTION))
    return max(value, buf[_P_FC])


@njit(cache=True)
def _external_force(buf: np.ndarray, t: float, x: float) -> float:
    force = buf[_S_FORCE] + buf[_P_FBIAS]
    if buf[_P_SPRING] > 0.0:
        compression = x - buf[_P_XSPRING]
        if compression > 0.0:
            force -= max(0.0, buf[_P_KSPRING] * compression + buf[_P_FSPRING])
    for i in range(int(buf[_S_NPULSES])):
        start = buf[_PULSES + 3 * i]
        if start <= t < start + buf[_PULSES + 3 * i + 1]:
            force += buf[_PULSES + 3 * i + 2]
    return force


@njit(cache=True)
def _reset_draws(buf: np.ndarray) -> None:
    buf[_S_BREAKAWAY_RUN] = _draw_breakaway(buf, buf[_P_FS], buf[_P_SPREAD_RUN])
    buf[_S_BREAKAWAY] = _draw_breakaway(buf, buf[_S_BREAKAWAY_RUN], buf[_P_SPREAD_EVENT])
    buf[_S_NOISE] = 0.0
    if buf[_P_ANALOG] > 0.0:
        buf[_S_NOISE] = buf[_P_NOISE_RMS] * _normal(buf, _RNG_INPUT)


@njit(cache=True)
def _step(buf: np.ndarray, h: float, noise_decay: float, demand_rpm: float) -> None:
    t = buf[_S_TIME]
    # Input: speed demand in volts, EMI noise on the analog line, limit, deadband.
    u = demand_rpm / RPM_PER_VOLT
    if buf[_P_ANALOG] > 0.0:
        noise = noise_decay * buf[_S_NOISE] + buf[_P_NOISE_RMS] * math.sqrt(
            1.0 - noise_decay * noise_decay) * _normal(buf, _RNG_INPUT)
        buf[_S_NOISE] = noise
        u += noise
    umax = buf[_P_UMAX]
    u = min(max(u, -umax), umax)
    deadband = buf[_P_DEADBAND]
    if deadband > 0.0:
        u = math.copysign(max(abs(u) - deadband, 0.0), u)
    u_low = buf[_P_ULOW]
    if u_low > 0.0:
        u *= u * u / (u * u + u_low * u_low)

    # Motor/pump: PI speed loop of G_V with set-valued motor friction, backward Euler; the
    # breakaway rises with the pressure across the pump (old pressures, the chambers' too).
    p1 = buf[_S_P1]
    p2 = buf[_S_P2]
    dp = p1 - p2
    a2 = buf[_P_A2]
    tau_p = buf[_P_TAUP]
    w = buf[_S_W]
    w_ref = buf[_P_KV] * u
    drive = a2 * w / h + (tau_p + h) * w_ref + buf[_S_INT]
    den = a2 / h + tau_p + buf[_P_TAUC] + h
    motor_breakaway = buf[_P_MFS] + buf[_P_MPB] * abs(dp)
    w_new, motor_stuck = set_valued_friction(drive, den, w, buf[_S_MSTUCK] > 0.0,
                                             motor_breakaway, buf[_P_MFC])
    if abs(w_new) < _TINY:
        w_new = 0.0
    buf[_S_MSTUCK] = 1.0 if motor_stuck else 0.0
    integral = buf[_S_INT] + h * (w_ref - w_new)
    buf[_S_INT] = integral if abs(integral) >= _TINY else 0.0
    buf[_S_W] = w_new

    # Pump flow with kinematic ripple; tooth openings crossed during this step.
    theta = buf[_S_THETA]
    flow = buf[_P_DP] * w_new
    ripple = buf[_P_RIPPLE]
    if ripple > 0.0 and w_new != 0.0:
        flow *= 1.0 + ripple * math.cos(buf[_P_TEETH] * theta)
    theta_new = theta + h * w_new
    buf[_S_THETA] = theta_new
    tooth = math.floor(theta_new * buf[_P_TEETH_PER_RAD])
    openings = abs(tooth - buf[_S_TOOTH])
    buf[_S_TOOTH] = tooth

    # Chambers (explicit, old velocity).
    x = buf[_S_X]
    v = buf[_S_V]
    area = buf[_P_AREA]
    offset = area * (x - buf[_P_XMID])
    v1 = buf[_P_V0] + offset
    v2 = buf[_P_V0] - offset
    xi = buf[_P_XI]
    rest_slip = buf[_P_XI_REST]
    if rest_slip > 0.0:
        # Low-speed slip: the shafts sink towards their bearings as the lift fades.
        lift = w_new / buf[_P_W_LIFT]
        xi += rest_slip / (1.0 + lift * lift)
    q = flow + buf[_S_QDIS] - area * v - xi * dp
    turbulent = buf[_P_XI_TURB]
    if turbulent > 0.0:
        # Turbulent slip, ~ sqrt(|dp|) above the transition pressure, laminar below it.
        q -= turbulent * dp / math.sqrt(abs(dp) + buf[_P_P_TURB])
    leak = buf[_P_L]
    pacc = buf[_P_PACC]
    q1 = q - leak * (p1 - pacc)
    q2 = -q - leak * (p2 - pacc)
    beta = buf[_P_BETA]
    p1 += h * beta / v1 * q1
    p2 += h * beta / v2 * q2
    if openings > 0.0:
        lost = openings * buf[_P_CDIP] * dp
        if w_new > 0.0:
            p1 -= beta / v1 * lost
        else:
            p2 += beta / v2 * lost
    excess = abs(p1 - p2) - buf[_P_PRELIEF]
    if excess > 0.0:
        sign = 1.0 if p1 > p2 else -1.0
        p1 -= sign * excess * v2 / (v1 + v2)
        p2 += sign * excess * v1 / (v1 + v2)
    p1 = max(p1, pacc)
    p2 = max(p2, pacc)
    buf[_S_P1] = p1
    buf[_S_P2] = p2

    # Load (implicit friction, new pressures), then position with the new velocity.
    mass = buf[_P_MASS]
    hydraulic = area * (p1 - p2)
    seal = buf[_P_CPF] * abs(hydraulic)
    breakaway = buf[_S_BREAKAWAY] + seal
    coulomb = buf[_P_FC] + seal
    drive = mass * v / h + hydraulic + _external_force(buf, t, x)
    den = mass / h + buf[_P_B] + buf[_P_CQ] * abs(v)
    was_stuck = buf[_S_STUCK] > 0.0
    tau_f = buf[_P_TAUF]
    if tau_f > 0.0:
        # Frictional memory: the contact state relaxes (backward Euler) towards the
        # Stribeck weight of the old speed within tau_f at rest, within the slip distance
        # v_s tau_f when sliding; it scales the excess for holding and for sliding.
        if v == 0.0:
            rate = h / tau_f
            contact = (buf[_S_CONTACT] + rate) / (1.0 + rate)
        else:
            ratio = abs(v) / buf[_P_VS]
            rate = h * (1.0 + ratio) / tau_f
            contact = (buf[_S_CONTACT] + rate * stribeck_weight(ratio)) / (1.0 + rate)
        buf[_S_CONTACT] = contact
        breakaway = coulomb + (breakaway - coulomb) * contact
        kinetic = breakaway
        weakening_force = buf[_P_WEAK_F]
        if weakening_force > 0.0 and not was_stuck:
            # Slip weakening: the slide from rest wears the holding strength within D_w.
            weakening = buf[_S_WEAKENING] / (1.0 + h * abs(v) / buf[_P_WEAK_D])
            buf[_S_WEAKENING] = weakening
            kinetic = max(coulomb, breakaway - weakening_force * (1.0 - weakening))
    else:
        kinetic = breakaway if was_stuck else stribeck_friction(abs(v), coulomb, breakaway,
                                                                buf[_P_VS])
    k_p = buf[_P_KP]
    if k_p > 0.0 and was_stuck:
        v_new, stuck = presliding_friction(drive, den, x - buf[_S_ANCHOR], h, k_p,
                                           buf[_P_CP], breakaway, kinetic)
    else:
        v_new, stuck = set_valued_friction(drive, den, v, was_stuck, breakaway, kinetic)
        if stuck and k_p > 0.0:
            # Sliding ends: the contacts take over deflected by the kinetic force (no jump
            # in friction) and carry the load's momentum from this step on.
            buf[_S_ANCHOR] = x - math.copysign(kinetic, v) / k_p
            v_new, stuck = presliding_friction(drive, den, x - buf[_S_ANCHOR], h, k_p,
                                               buf[_P_CP], breakaway, kinetic)
    if not stuck and buf[_P_VSF] > 0.0:
        # Velocity strengthening: the seals' friction rising with speed, implicit in v_new.
        v_new = strengthened_velocity(v_new, den, buf[_P_VSF], buf[_P_VSV])
    if abs(v_new) < _TINY:
        v_new = 0.0
    if tau_f > 0.0 and not stuck and v_new != 0.0:
        # Directional memory: breaking away against the last sliding direction meets the
        # fresh junctions on the other side, at least as aged as lambda_r.
        direction = 1.0 if v_new > 0.0 else -1.0
        if was_stuck and direction == -buf[_S_DIRECTION]:
            buf[_S_CONTACT] = max(buf[_S_CONTACT], buf[_P_LAMBDA_R])
        buf[_S_DIRECTION] = direction
    buf[_S_FRICTION] = mass * v_new / h - drive
    x_new = x + h * v_new
    if x_new <= 0.0 or x_new >= buf[_P_STROKE]:
        x_new = min(max(x_new, 0.0), buf[_P_STROKE])
        v_new = 0.0
        stuck = True
        buf[_S_ANCHOR] = x_new
    if stuck and not was_stuck:
        buf[_S_WEAKENING] = 1.0
        buf[_S_BREAKAWAY] = _draw_breakaway(buf, buf[_S_BREAKAWAY_RUN], buf[_P_SPREAD_EVENT])
    buf[_S_STUCK] = 1.0 if stuck else 0.0
    buf[_S_V] = v_new
    buf[_S_X] = x_new
    buf[_S_TIME] = t + h


@njit(cache=True)
def _encoder_count(buf: np.ndarray) -> int:
    counts = buf[_S_X] / buf[_P_RES]
    if buf[_P_ENC_NOISE] > 0.0:
        counts += buf[_P_ENC_NOISE] * _normal(buf, _RNG_SENSOR)
    return (int(buf[_P_PRESET]) + int(math.floor(counts))) % ENCODER_MODULUS


@njit(cache=True)
def _advance(buf: np.ndarray, duration: float, demand_rpm: float) -> int:
    if not duration >= 0.0:
        raise ValueError('duration must be a non-negative number of seconds')
    if not abs(demand_rpm) < math.inf:
        raise ValueError('motor_speed_rpm must be finite')
    h = buf[_P_H]
    steps = int(duration / h + 1e-9)
    decay = buf[_P_NOISE_DECAY]
    for _ in range(steps):
        _step(buf, h, decay, demand_rpm)
    rest = duration - steps * h
    if rest > 1e-9 * h:
        _step(buf, rest, math.exp(-buf[_P_NOISE_RATE] * rest), demand_rpm)
    return _encoder_count(buf)


@njit(cache=True)
def _advance_many(buf: np.ndarray, tick: float,
                  demands_rpm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = demands_rpm.shape[0]
    counts = np.empty(n, dtype=np.int64)
    positions = np.empty(n)
    for i in range(n):
        counts[i] = _advance(buf, tick, demands_rpm[i])
        positions[i] = buf[_S_X]
    return counts, positions


TRUTH_FIELDS = ('time', 'position', 'velocity', 'p1', 'p2', 'pressure_difference',
                'pump_speed', 'friction_force', 'external_force', 'flow_disturbance')
"""Columns :meth:`Plant.advance_recording` writes, in order (the :class:`PlantTruth` fields)."""


@njit(cache=True)
def _advance_recording(buf: np.ndarray, duration: float, demand_rpm: float,
                       truth: np.ndarray, counts: np.ndarray, start: int, stop: int) -> None:
    for row in range(start, stop):
        counts[row] = _advance(buf, duration, demand_rpm)
        t = buf[_S_TIME]
        x = buf[_S_X]
        truth[row, 0] = t
        truth[row, 1] = x
        truth[row, 2] = buf[_S_V]
        truth[row, 3] = buf[_S_P1]
        truth[row, 4] = buf[_S_P2]
        truth[row, 5] = buf[_S_P1] - buf[_S_P2]
        truth[row, 6] = buf[_S_W]
        truth[row, 7] = buf[_S_FRICTION]
        truth[row, 8] = _external_force(buf, t, x)
        truth[row, 9] = buf[_S_QDIS]


@njit(cache=True)
def _with_sensor_noise(buf: np.ndarray, value: float, noise: float) -> float:
    if noise > 0.0:
        value += noise * _normal(buf, _RNG_SENSOR)
    return value


def _parameter_vector(params: PlantParameters) -> np.ndarray:
    h = params.time_step
    tau_p = params.gv_numerator_s / params.motor_gain
    noise_rate = 2.0 * math.pi * params.analog_noise_bandwidth
    values = {
        _P_H: h, _P_AREA: params.area, _P_MASS: params.mass, _P_B: params.viscous_friction,
        _P_BETA: params.bulk_modulus, _P_V0: params.volume, _P_XMID: params.stroke / 2,
        _P_STROKE: params.stroke, _P_DP: params.pump_displacement,
        _P_XI: (1.0 - params.turbulent_slip_fraction) * params.cross_port_leakage,
        _P_XI_TURB: params.turbulent_slip_fraction * params.cross_port_leakage * math.sqrt(
            params.turbulent_slip_reference + params.turbulent_slip_transition),
        _P_P_TURB: params.turbulent_slip_transition, _P_L: params.leakage,
        _P_PACC: params.accumulator_pressure, _P_PRELIEF: params.relief_pressure,
        _P_KV: params.motor_gain, _P_A2: params.gv_denominator_s2, _P_TAUP: tau_p,
        _P_TAUC: params.gv_denominator_s - tau_p,
        _P_UMAX: params.max_motor_speed_rpm / RPM_PER_VOLT,
        _P_DEADBAND: params.motor_deadband,
        _P_MFS: params.gv_numerator_s * params.motor_static_friction,
        _P_MFC: params.gv_numerator_s * params.motor_coulomb_friction,
        _P_TEETH: float(params.pump_tooth_count), _P_RIPPLE: params.pump_flow_ripple,
        _P_CDIP: params.tooth_dip_compliance, _P_FC: params.coulomb_friction,
        _P_FS: params.static_friction, _P_VS: params.stribeck_velocity,
        _P_CQ: params.quadratic_friction, _P_CPF: params.pressure_friction,
        _P_SPREAD_RUN: params.static_friction_spread_run,
        _P_SPREAD_EVENT: params.static_friction_spread_event,
        _P_SPRING: float(params.spring_attached), _P_KSPRING: params.spring_rate,
        _P_FSPRING: params.spring_offset, _P_XSPRING: params.spring_contact_position,
        _P_FBIAS: params.bias_force, _P_ANALOG: float(params.input_mode == 'analog'),
        _P_NOISE_RMS: params.analog_noise_rms, _P_NOISE_RATE: noise_rate,
        _P_NOISE_DECAY: math.exp(-noise_rate * h), _P_RES: params.encoder_resolution,
        _P_PRESET: float(params.encoder_preset), _P_ENC_NOISE: params.encoder_noise,
        _P_P_NOISE: params.pressure_noise, _P_W_NOISE: params.speed_noise,
        _P_TEETH_PER_RAD: params.pump_tooth_count / (2.0 * math.pi),
        _P_ULOW: params.motor_low_speed_voltage, _P_TAUF: params.friction_memory_time,
        _P_KP: params.presliding_stiffness,
        _P_CP: 2.0 * math.sqrt(params.presliding_stiffness * params.mass),
        _P_LAMBDA_R: params.reversal_contact_state,
        _P_MPB: params.gv_numerator_s * params.motor_pressure_breakaway,
        _P_WEAK_F: params.slip_weakening_force, _P_WEAK_D: params.slip_weakening_distance,
        _P_XI_REST: params.pump_rest_slip, _P_W_LIFT: params.pump_lift_speed,
        _P_VSF: params.velocity_strengthening_force,
        _P_VSV: params.velocity_strengthening_speed,
    }
    vector = np.zeros(_NP)
    for index, value in values.items():
        vector[index - _P] = value
    return vector


class Plant:
    """The nonlinear EHA plant, advanced in control ticks.

    ``advance(0.001, rpm)`` runs one 1 ms tick with the speed demand held and returns the
    encoder count; the rest of the API sets disturbances and reads signals. For timing
    jitter, ``advance`` takes any duration exactly and ``timing_rng`` is a numpy generator
    seeded with the plant (independent of the plant's own streams) to draw it from.
    """

    def __init__(self, params: PlantParameters | None = None, seed: int = 0) -> None:
        """Build the plant and reset it with ``seed``."""
        self.params = PlantParameters() if params is None else params
        self._buf = np.zeros(_BUF_SIZE)
        self._buf[_P:_P + _NP] = _parameter_vector(self.params)
        self._state = self._buf[:_NS]
        self._seed = seed
        self.reset(seed)

    def reset(self, seed: int | None = None, initial_position: float | None = None) -> None:
        """Return to rest: zero speed, no inputs, chambers about ``initial_pressure``.

        The pressure difference balances the static external force at the start position.

        ``seed`` (default: the last one) reseeds every random stream, the per-run breakaway
        force and ``timing_rng``; ``initial_position`` defaults to the parameter.
        """
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
                raise ValueError(f'seed must be a non-negative integer, got {seed!r}')
            self._seed = int(seed)
        position = self.params.initial_position if initial_position is None \
            else float(initial_position)
        if not 0 <= position <= self.params.stroke:
            raise ValueError(f'initial_position must lie in [0, {self.params.stroke}], '
                             f'got {initial_position!r}')
        kernel_seq, timing_seq = np.random.SeedSequence(self._seed).spawn(2)
        words = kernel_seq.generate_state(18, dtype=np.uint64).astype(np.float64)
        self._buf[:_NS] = 0.0
        self._buf[_PULSES:] = 0.0
        for i, k in enumerate((_RNG_INPUT, _RNG_FRICTION, _RNG_SENSOR)):
            block = words[6 * i:6 * i + 6]
            self._buf[k:k + 3] = np.mod(block[:3], _M1)
            self._buf[k + 3:k + 6] = np.mod(block[3:], _M2)
            self._buf[k] = max(self._buf[k], 1.0)
            self._buf[k + 3] = max(self._buf[k + 3], 1.0)
        self.timing_rng = np.random.default_rng(timing_seq)
        state = self._state
        state[_S_X] = position
        # The load starts held: the pressure difference balances the static external force
        # (spring, bias chamber) at the start position, as when the test begins from rest
        # under control (section 6.2's bias tests).
        hold = -_external_force(self._buf, 0.0, position) / self.params.area
        state[_S_P1] = self.params.initial_pressure + hold / 2
        state[_S_P2] = self.params.initial_pressure - hold / 2
        state[_S_STUCK] = 1.0
        state[_S_MSTUCK] = 1.0
        state[_S_CONTACT] = self.params.initial_contact_state
        state[_S_WEAKENING] = 1.0
        state[_S_ANCHOR] = position  # the contacts relaxed
        _reset_draws(self._buf)

    @property
    def time(self) -> float:
        """Simulated time since reset (s)."""
        return float(self._state[_S_TIME])

    def advance(self, duration: float, motor_speed_rpm: float) -> int:
        """Advance ``duration`` s with the demand held; return the encoder count.

        ``motor_speed_rpm`` is the speed demand as the SMT-BD1 receives it (the analog line
        in mode ``analog`` carries ``rpm / 400`` V). Any ``duration >= 0`` is exact: whole
        steps plus one shorter step, so a jittered tick needs no rounding.
        """
        return _advance(self._buf, duration, motor_speed_rpm)

    def advance_many(self, tick: float,
                     motor_speed_rpm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one ``tick`` per demand; return encoder counts and positions after each."""
        demands = np.ascontiguousarray(motor_speed_rpm, dtype=np.float64)
        if demands.ndim != 1:
            raise ValueError(f'motor_speed_rpm must be one-dimensional, got {demands.shape}')
        return _advance_many(self._buf, float(tick), demands)

    def advance_recording(self, duration: float, motor_speed_rpm: float, truth: np.ndarray,
                          counts: np.ndarray, start: int, stop: int) -> None:
        """Advance ``stop - start`` ticks of ``duration`` s with the demand held, recording.

        After tick ``row`` (``start <= row < stop``) the encoder count goes to ``counts[row]``
        and the truth to ``truth[row]`` (float64, shape ``(n, len(TRUTH_FIELDS))``; counts
        int64). The same as :meth:`advance` and :meth:`truth` once per tick, in one call: the
        batch runner's recording path, which advances until the demand may next change.
        """
        _advance_recording(self._buf, duration, motor_speed_rpm, truth, counts, start, stop)

    def encoder_count(self) -> int:
        """Return the ISC3N count ``(preset + floor(x / resolution + noise)) mod 2^32``."""
        return _encoder_count(self._buf)

    def measured_motor_speed(self) -> float:
        """Return the motor (= pump) speed signal with its noise (rad/s)."""
        return _with_sensor_noise(self._buf, self._state[_S_W], self.params.speed_noise)

    def set_external_force(self, force: float) -> None:
        """Hold a user force (N, positive along +x) on the load from now on."""
        self._state[_S_FORCE] = _finite('force', force)

    def set_flow_disturbance(self, flow: float) -> None:
        """Hold a flow disturbance ``Q_dis`` (m^3/s, adds to the pump flow) from now on."""
        self._state[_S_QDIS] = _finite('flow', flow)

    def add_force_pulse(self, start: float, duration: float, force: float) -> None:
        """Schedule a hammer blow: ``force`` (N) during ``[start, start + duration)`` s."""
        count = int(self._state[_S_NPULSES])
        if count >= MAX_FORCE_PULSES:
            raise ValueError(f'at most {MAX_FORCE_PULSES} force pulses can be scheduled')
        if not _finite('duration', duration) > 0:
            raise ValueError(f'duration must be positive, got {duration!r}')
        row = _PULSES + 3 * count
        self._buf[row:row + 3] = (_finite('start', start), duration, _finite('force', force))
        self._state[_S_NPULSES] = count + 1

    def clear_force_pulses(self) -> None:
        """Remove every scheduled hammer pulse."""
        self._state[_S_NPULSES] = 0.0
        self._buf[_PULSES:] = 0.0

    def truth(self) -> PlantTruth:
        """Return the true plant signals now."""
        s = self._state
        return PlantTruth(
            time=float(s[_S_TIME]), position=float(s[_S_X]), velocity=float(s[_S_V]),
            p1=float(s[_S_P1]), p2=float(s[_S_P2]),
            pressure_difference=float(s[_S_P1] - s[_S_P2]), pump_speed=float(s[_S_W]),
            friction_force=float(s[_S_FRICTION]),
            external_force=float(_external_force(self._buf, s[_S_TIME], s[_S_X])),
            flow_disturbance=float(s[_S_QDIS]))

    def get_state(self) -> dict[str, float]:
        """Return the integrator state by name (for tests and checkpoints)."""
        return {name: float(self._state[index]) for name, index in _STATE_NAMES.items()}

    def set_state(self, **values: float) -> None:
        """Overwrite named state entries (names as in ``get_state``)."""
        unknown = sorted(set(values) - set(_STATE_NAMES))
        if unknown:
            raise ValueError(f'unknown state entry(ies): {", ".join(unknown)}')
        for name, value in values.items():
            self._state[_STATE_NAMES[name]] = _finite(name, value)
        if 'pump_angle' in values:
            self._state[_S_TOOTH] = math.floor(
                self._state[_S_THETA] * self.params.pump_tooth_count / (2.0 * math.pi))


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.number) \
            or not math.isfinite(value):
        raise ValueError(f'{name} must be a finite number, got {value!r}')
    return float(value)
