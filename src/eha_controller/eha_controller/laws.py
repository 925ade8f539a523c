"""Outer-loop position control laws of the EHA (thesis chapters 4 and 5, appendix D 7).

Every law maps the position error ``e = reference - position`` [m] to the amplifier demand
``u = Kp(e) * e`` [V], clamped to the +-10 V demand range (400 rpm per volt, 4000 rpm full
scale). The laws:

- ``proportional``: ``Kp = kp`` (585 V/m, section 4.1);
- ``switched_gain``: ``kp`` while ``|e| >= switched_gain_threshold``, ``kp + switched_gain``
  inside it (585 and 3585 V/m around 5 um, section 4.2);
- ``fuzzy``: ``Kp`` from a fuzzy system (Sugeno or Mamdani, ``.fis`` or YAML) evaluated at
  ``|e|`` (sections 5.7, 5.8), or any one- or two-input system giving the gain or, with
  ``fis_output='control'``, the demand itself (:class:`FuzzyLaw`);
- ``nonlinear_pi``: ``kp * e`` plus an integrator that integrates only while
  ``|e| < integrator_threshold`` (appendix D 7.2);
- ``load_compensated``: the switched gain and a switched integrator plus the speed demand
  of the reference's own speed and of the cross-port leakage ``xi (p1 - p2)`` when the
  chamber pressure difference is measured (beyond the thesis: ``docs/beyond-load.md``).

Each law can apply the motor-speed threshold of section 5.8 (:func:`apply_motor_speed_threshold`);
it is on (1 rpm) by default for ``fuzzy`` only.
"""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple, Protocol

from eha_amplifier.protocol import RPM_PER_VOLT, VOLTS_LIMIT

from .fis import config_path, load_system
from .fuzzy import FuzzySystem

KP_MAX = 5000.0
"""Upper bound on any proportional gain [V/m]. The linear EHA model (appendix E, Eq. 4) has
26 dB gain margin at Kp = 585 and 10 dB at 3585 (appendix D 7.3); 5000 V/m keeps 7 dB."""
THRESHOLD_MIN = 50e-9
"""Smallest error threshold [m]: one encoder increment."""
THRESHOLD_MAX = 1e-3
"""Largest error threshold [m]: the start of the 'large error' range (section 5.7)."""
MOTOR_SPEED_THRESHOLD_MAX = 40.0
"""Largest motor-speed threshold [rpm]: 1 % of the 4000 rpm full scale."""
KI_MAX = 5000.0
"""Largest integral gain [V/(m s)], above the 500 to 1500 tried in appendix D 7.2."""
LEAKAGE_MAX = 1.5e-12
"""Largest cross-port leakage coefficient [m^3/(s Pa)], ten times Table 2.1's."""
ON_TARGET_ERROR = 1e-12
"""Largest error [m] the fuzzy law takes as zero: the floating-point rounding of an on-target
``reference - count * 50 nm`` (a few 1e-18 m over the stroke), not a position error, so the
motor-speed threshold keeps its zero demand zero (section 5.8)."""


class ControlOutput(NamedTuple):
    """Result of one control step (a named tuple: built 1000 times a second)."""

    volts: float
    """Amplifier demand [V], within +-VOLTS_LIMIT."""
    gain: float
    """Proportional gain used in this step [V/m]."""
    clamped: bool
    """True if the demand was limited to +-VOLTS_LIMIT."""
    threshold_raised: bool
    """True if the motor-speed threshold raised the demand."""
    integral: float = 0.0
    """Integrator contribution [V] included in ``volts`` (``nonlinear_pi``; with the
    feed-forwards for ``load_compensated``; else 0)."""


@dataclass(frozen=True)
class ParameterSpec:
    """Machine-readable description of one law parameter (for ROS ParameterDescriptors)."""

    name: str
    description: str
    default: float | str
    minimum: float | None
    maximum: float | None
    unit: str


def _param(
    default: float | str,
    description: str,
    minimum: float | None = None,
    maximum: float | None = None,
    unit: str = '',
) -> Any:
    meta = {'description': description, 'minimum': minimum, 'maximum': maximum, 'unit': unit}
    return field(default=default, metadata=meta)


def _validate(params: Any) -> None:
    """Coerce numeric fields to float and check them against their documented range."""
    for f in fields(params):
        value = getattr(params, f.name)
        if isinstance(f.default, str):
            if not isinstance(value, str):
                raise ValueError(f'{f.name} must be a string, got {value!r}')
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f'{f.name} must be a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f'{f.name} must be finite, got {value}')
        low, high, unit = f.metadata['minimum'], f.metadata['maximum'], f.metadata['unit']
        if not low <= value <= high:
            raise ValueError(
                f'{f.name} = {value:g} {unit} is outside its valid range [{low:g}, {high:g}] '
                f'{unit} ({f.metadata["description"]})'
            )
        object.__setattr__(params, f.name, value)


def _kp() -> Any:
    return _param(585.0, 'proportional gain K_P', 1.0, KP_MAX, 'V/m')


def _switched_gain() -> Any:
    return _param(
        3000.0, 'gain added to kp while |error| < switched_gain_threshold', 0.0, KP_MAX, 'V/m'
    )


def _switched_gain_threshold() -> Any:
    return _param(
        5e-6, 'error magnitude below which switched_gain is added', THRESHOLD_MIN,
        THRESHOLD_MAX, 'm',
    )


def _motor_speed_threshold(default: float) -> Any:
    return _param(
        default,
        'motor-speed threshold: a non-zero demand below it is raised to it (0 = off)',
        0.0, MOTOR_SPEED_THRESHOLD_MAX, 'rpm',
    )


@dataclass(frozen=True)
class ProportionalParameters:
    """Parameters of the ``proportional`` law."""

    kp: float = _kp()
    motor_speed_threshold: float = _motor_speed_threshold(0.0)

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class SwitchedGainParameters:
    """Parameters of the ``switched_gain`` law."""

    kp: float = _kp()
    switched_gain: float = _switched_gain()
    switched_gain_threshold: float = _switched_gain_threshold()
    motor_speed_threshold: float = _motor_speed_threshold(0.0)

    def __post_init__(self) -> None:
        _validate(self)
        if self.kp + self.switched_gain > KP_MAX:
            raise ValueError(
                f'kp + switched_gain = {self.kp + self.switched_gain:g} V/m exceeds '
                f'{KP_MAX:g} V/m (gain margin of the linear model)'
            )


FIS_OUTPUTS = ('gain', 'control')
"""Meanings of a fuzzy law's system output: the gain [V/m] or the demand [V]."""


@dataclass(frozen=True)
class FuzzyParameters:
    """Parameters of the ``fuzzy`` law."""

    fis_file: str = _param(
        '', 'fuzzy system file (.fis or .yaml, Sugeno or Mamdani, one or two inputs); '
        'empty: the shipped config/eha_fuzzy.fis'
    )
    fis_output: str = _param(
        'gain', "what the system's output is: 'gain' (V/m, times the error) or 'control' (V)"
    )
    motor_speed_threshold: float = _motor_speed_threshold(1.0)

    def __post_init__(self) -> None:
        _validate(self)
        if self.fis_output not in FIS_OUTPUTS:
            raise ValueError(f'fis_output must be one of {list(FIS_OUTPUTS)}, got '
                             f'{self.fis_output!r}')


@dataclass(frozen=True)
class NonlinearPIParameters:
    """Parameters of the ``nonlinear_pi`` law."""

    kp: float = _kp()
    ki: float = _param(
        500.0, 'integral gain K_I, integrating only while |error| < integrator_threshold',
        0.0, KI_MAX, 'V/(m s)',
    )
    integrator_threshold: float = _param(
        5e-6, 'error magnitude below which the integrator integrates', THRESHOLD_MIN,
        THRESHOLD_MAX, 'm',
    )
    motor_speed_threshold: float = _motor_speed_threshold(0.0)

    def __post_init__(self) -> None:
        _validate(self)


PRESSURE_SENSOR_MODES = ('used', 'ignored')
"""Values of ``LoadCompensatedParameters.pressure_sensor``."""


def _low_pass(value: float, reading: float, dt: float, tau: float) -> float:
    """One step of a first-order low-pass of time constant ``tau`` (0: the reading itself)."""
    return reading if tau == 0.0 else value + (1.0 - math.exp(-dt / tau)) * (reading - value)


@dataclass(frozen=True)
class LoadCompensatedParameters:
    """Parameters of the ``load_compensated`` law (plant constants: Table 2.1)."""

    kp: float = _kp()
    switched_gain: float = _switched_gain()
    switched_gain_threshold: float = _switched_gain_threshold()
    ki: float = _param(
        3000.0, 'integral gain K_I, integrating while |error| < integrator_threshold or the '
        'reference moves',
        0.0, KI_MAX, 'V/(m s)',
    )
    integrator_threshold: float = _param(
        20e-6, 'error magnitude below which the integrator integrates (under load)',
        THRESHOLD_MIN, THRESHOLD_MAX, 'm',
    )
    load_pressure: float = _param(
        100e3, 'measured |p1 - p2| from which the load counts and the integrator works near '
        'the target (always without a pressure reading)', 0.0, 10e6, 'Pa',
    )
    velocity_gain: float = _param(
        0.013590, 'load speed per volt of demand K_v = kappa_v Dp / A', 1e-3, 0.1,
        'm/(s V)',
    )
    reference_acceleration: float = _param(
        0.05, 'largest change of the reference speed fed forward, per second; a larger one '
        'is a step, not fed forward', 0.0, 100.0, 'm/s^2',
    )
    cross_port_leakage: float = _param(
        1.5e-13, 'pump cross-port leakage xi of the pressure feed-forward (0 = off)',
        0.0, LEAKAGE_MAX, 'm^3/(s Pa)',
    )
    pressure_filter_time: float = _param(
        0.5, 'time constant of the low-pass filter on the measured pressure difference',
        0.0, 1.0, 's',
    )
    area: float = _param(5.05e-4, 'actuator pressure area A', 1e-5, 1e-2, 'm^2')
    error_deadband: float = _param(
        150e-9, 'error magnitude taken as on target: no proportional or integral action '
        '(0 = none)', 0.0, THRESHOLD_MAX, 'm',
    )
    pressure_sensor: str = _param(
        'used', "'used': the pressure reading feeds the leakage forward and gates the "
        "integrator; 'ignored': the law without the sensor (readings dropped)")
    pressure_gain: float = _param(
        4.73e7, 'chamber pressure rate per volt against a stuck load A K_v / C, C = V / (2 '
        'beta)', 1e5, 1e10, 'Pa/(V s)',
    )
    hold_time: float = _param(
        0.15, 'time constant with which, on target under load, the integrator nulls the '
        'pressure drift (0 = it holds still)', 0.0, 10.0, 's',
    )
    pressure_rate_time: float = _param(
        0.05, 'time constant of the pressure-rate estimate (the difference of two low-pass '
        'filters, this one and three times it)', 1e-3, 1.0, 's',
    )
    reversal_travel: float = _param(
        15e-6, 'pump travel fed forward when the reference reverses (without a measured load): '
        'the oil-column compression that turns the friction around, 2 F_s / k_h (0 = off)',
        0.0, 1e-3, 'm',
    )
    reversal_time: float = _param(
        0.1, 'time over which reversal_travel is fed forward', 1e-3, 10.0, 's',
    )
    still_time: float = _param(
        0.02, 'time the load has to stay within one encoder count to count as stuck (its '
        'next move is a breakaway)', 1e-3, 1.0, 's',
    )
    friction_band: float = _param(
        60e3, 'smallest expected pressure difference between the breakaways up and down, '
        '2 F_s / A at -30 %: where a breakaway not yet measured is taken', 0.0, 10e6, 'Pa',
    )
    centring_time: float = _param(
        0.6, 'time constant with which, on target under load, the hold moves the pressure to '
        'the middle of the friction band (0 = it holds the pressure where it is)',
        0.0, 10.0, 's',
    )
    centring_rate: float = _param(
        20e3, 'largest pressure rate of that move', 0.0, 1e6, 'Pa/s',
    )
    pump_floor: float = _param(
        0.3, 'under load with the reference held, the smallest demand as a fraction of the '
        'one that balances the leakage (feed-forward plus integrator): the pump never stops',
        0.0, 1.0, '1',
    )
    motor_speed_threshold: float = _motor_speed_threshold(0.0)
    tracking_floor: float = _param(
        0.05, 'under load while the reference moves no faster than tracking_floor_speed, the '
        'smallest demand as a fraction of the leakage feed-forward: the pump does not reverse '
        '(0 = off)', 0.0, 1.0, '1',
    )
    tracking_floor_speed: float = _param(
        2.0, 'largest reference speed at which tracking_floor acts, in units of the load speed '
        'the leakage alone gives, xi |p1 - p2| / A', 0.0, 10.0, '1',
    )

    def __post_init__(self) -> None:
        _validate(self)
        if self.pressure_sensor not in PRESSURE_SENSOR_MODES:
            raise ValueError(f'pressure_sensor must be one of {list(PRESSURE_SENSOR_MODES)}, '
                             f'got {self.pressure_sensor!r}')
        if self.kp + self.switched_gain > KP_MAX:
            raise ValueError(
                f'kp + switched_gain = {self.kp + self.switched_gain:g} V/m exceeds '
                f'{KP_MAX:g} V/m (gain margin of the linear model)'
            )


def apply_motor_speed_threshold(
    volts: float, error: float, threshold_rpm: float
) -> tuple[float, bool]:
    """Raise a non-zero demand below ``threshold_rpm`` to the threshold (section 5.8).

    The raised demand takes the sign of ``error`` (of ``volts`` if the error is exactly
    zero). A zero demand and a threshold of 0 leave ``volts`` unchanged. Returns the demand
    and whether it was raised.
    """
    floor = threshold_rpm / RPM_PER_VOLT
    if volts == 0.0 or abs(volts) >= floor:
        return volts, False
    return math.copysign(floor, error if error != 0.0 else volts), True


def clamp_volts(volts: float) -> tuple[float, bool]:
    """Limit ``volts`` to +-VOLTS_LIMIT; return the demand and whether it was limited."""
    if volts > VOLTS_LIMIT:
        return VOLTS_LIMIT, True
    if volts < -VOLTS_LIMIT:
        return -VOLTS_LIMIT, True
    return volts, False


_INF = math.inf
_ONE_COUNT = 1.5 * THRESHOLD_MIN
"""Largest move [m] of a resting load: within one encoder count (and rounding)."""
_new_output = tuple.__new__
"""Builds a :class:`ControlOutput` from a tuple of all five fields, without the named
constructor's keyword handling (half its cost, once per tick)."""


def _check_step(error: float, dt: float) -> None:
    """Raise ``ValueError`` unless ``error`` is finite and ``dt`` finite and >= 0."""
    if not -_INF < error < _INF:
        raise ValueError(f'error must be finite, got {error}')
    if not 0.0 <= dt < _INF:
        raise ValueError(f'dt must be finite and >= 0, got {dt}')


class _GainLaw(ABC):
    """Memoryless law ``u = gain(e) * e`` with threshold and clamp.

    The output of the last non-zero error is kept: the position moves in 50 nm encoder
    counts, so most 1 kHz updates repeat the previous error and return the same output.
    """

    name = ''

    def __init__(self, motor_speed_threshold: float) -> None:
        self._threshold = motor_speed_threshold
        self._last_error = 0.0
        self._last_output = ControlOutput(0.0, 0.0, False, False)

    @abstractmethod
    def gain(self, error: float) -> float:
        """Return the proportional gain [V/m] at ``error`` [m]."""

    def update(self, error: float, dt: float) -> ControlOutput:
        """Return the demand for ``error`` [m]; ``dt`` [s] is unused by memoryless laws."""
        if not (-_INF < error < _INF and 0.0 <= dt < _INF):
            _check_step(error, dt)
        if error == self._last_error and error != 0.0:  # a zero error keeps its sign: recompute
            return self._last_output
        gain = self.gain(error)
        volts, raised = apply_motor_speed_threshold(gain * error, error, self._threshold)
        volts, clamped = clamp_volts(volts)
        self._last_error = error
        output = self._last_output = _new_output(ControlOutput, (volts, gain, clamped, raised,
                                                                 0.0))
        return output

    def reset(self) -> None:
        """Forget internal state: memoryless laws have none."""
        return None


class ProportionalLaw(_GainLaw):
    """``proportional``: constant gain ``kp`` (thesis 4.1)."""

    name = 'proportional'

    def __init__(self, params: ProportionalParameters | None = None) -> None:
        self.params = params or ProportionalParameters()
        super().__init__(self.params.motor_speed_threshold)

    def gain(self, error: float) -> float:
        """Return ``kp``."""
        return self.params.kp


class SwitchedGainLaw(_GainLaw):
    """``switched_gain``: ``kp + switched_gain`` inside the threshold, else ``kp`` (4.2)."""

    name = 'switched_gain'

    def __init__(self, params: SwitchedGainParameters | None = None) -> None:
        self.params = params or SwitchedGainParameters()
        super().__init__(self.params.motor_speed_threshold)
        self._inner = self.params.kp + self.params.switched_gain

    def gain(self, error: float) -> float:
        """Return ``kp`` for ``|e| >= switched_gain_threshold``, else the raised gain."""
        if abs(error) >= self.params.switched_gain_threshold:
            return self.params.kp
        return self._inner


@functools.lru_cache(maxsize=8)
def _load_system_cached(path: str, modified_ns: int) -> FuzzySystem:
    """Parse a FIS file once per (path, modification time): batch runs build many laws."""
    del modified_ns  # part of the cache key only
    return load_system(path)


class FuzzyLaw(_GainLaw):
    """``fuzzy``: the demand from a fuzzy system of the error (sections 5.7, 5.8).

    Any one-output Sugeno or Mamdani system with one or two inputs:

    - input 1 is the error [m]: ``|e|`` when the input's range has no negative values (the
      thesis's system), the signed ``e`` when it has;
    - input 2, if present, is the error rate ``de/dt`` [m/s], the backward difference of the
      error over the step's ``dt`` (0 at the first step, after :meth:`reset` and when
      ``dt`` is 0);
    - ``fis_output='gain'`` (default): the output is the gain ``Kp`` [V/m] and the demand is
      ``Kp * e``; ``'control'``: the output is the demand itself [V] (``gain`` reports
      ``u / e``, 0 at ``e = 0``).

    The motor-speed threshold and the +-10 V clamp apply in both modes; an error within
    :data:`ON_TARGET_ERROR` of zero is zero.
    """

    name = 'fuzzy'

    def __init__(
        self, params: FuzzyParameters | None = None, system: FuzzySystem | None = None
    ) -> None:
        """Use ``system`` if given, else load ``params.fis_file`` (default: shipped FIS)."""
        self.params = params or FuzzyParameters()
        super().__init__(self.params.motor_speed_threshold)
        if system is None:
            path = Path(self.params.fis_file) if self.params.fis_file else config_path()
            try:
                modified = path.stat().st_mtime_ns
            except OSError as exc:
                raise ValueError(f'fis_file: cannot read {path}: {exc.strerror}') from None
            system = _load_system_cached(str(path), modified)
        if len(system.inputs) not in (1, 2) or len(system.outputs) != 1:
            raise ValueError(
                f'fis_file: the fuzzy law needs a one- or two-input, one-output system, '
                f'{system.name!r} has {len(system.inputs)} inputs and '
                f'{len(system.outputs)} outputs'
            )
        self.system = system
        self._control = self.params.fis_output == 'control'
        self._two_inputs = len(system.inputs) == 2
        self._signed = system.inputs[0].range[0] < 0.0
        self._f = system.evaluator()
        self._previous: float | None = None
        self._memoryless = not (self._two_inputs or self._control)

    def _value(self, error: float, rate: float) -> float:
        x = error if self._signed else abs(error)
        return self._f(x, rate) if self._two_inputs else self._f(x)

    def gain(self, error: float) -> float:
        """Return the gain at ``error`` (at zero error rate): ``Kp`` or ``u / e``."""
        if self._memoryless:
            return self._f(error if self._signed else abs(error))
        value = self._value(error, 0.0)
        if not self._control:
            return value
        return value / error if error != 0.0 else 0.0

    def update(self, error: float, dt: float) -> ControlOutput:
        """Return the demand for ``error`` [m] after ``dt`` [s]."""
        if -ON_TARGET_ERROR <= error <= ON_TARGET_ERROR:
            error = 0.0
        if self._memoryless:
            return super().update(error, dt)
        if not (-_INF < error < _INF and 0.0 <= dt < _INF):
            _check_step(error, dt)
        previous = self._previous
        rate = 0.0 if previous is None or dt == 0.0 else (error - previous) / dt
        self._previous = error
        value = self._value(error, rate)
        if self._control:
            volts = value
            gain = value / error if error != 0.0 else 0.0
        else:
            gain = value
            volts = value * error
        volts, raised = apply_motor_speed_threshold(volts, error, self._threshold)
        volts, clamped = clamp_volts(volts)
        return _new_output(ControlOutput, (volts, gain, clamped, raised, 0.0))

    def reset(self) -> None:
        """Forget the previous error (the error rate restarts at 0)."""
        self._previous = None


class NonlinearPILaw:
    """``nonlinear_pi``: ``kp * e`` plus an integrator active only near the target (D 7.2).

    The integrator input is zero while ``|e| >= integrator_threshold`` (its output holds).
    Anti-windup by clamping: after each forward-Euler step the integrator contribution
    ``u_i`` is limited so that ``kp * e + u_i`` lies within +-VOLTS_LIMIT. If a change of the
    proportional term has already put ``u_i`` outside that band, ``u_i`` may move back
    toward it but not further out, so it never winds up past what saturates the demand.
    """

    name = 'nonlinear_pi'

    def __init__(self, params: NonlinearPIParameters | None = None) -> None:
        self.params = params or NonlinearPIParameters()
        self._integral_volts = 0.0

    @property
    def integral_volts(self) -> float:
        """Integrator contribution ``u_i`` [V]."""
        return self._integral_volts

    def gain(self, error: float) -> float:
        """Return ``kp``."""
        return self.params.kp

    def update(self, error: float, dt: float) -> ControlOutput:
        """Integrate (if inside the threshold) and return the demand for ``error`` [m]."""
        if not (-_INF < error < _INF and 0.0 <= dt < _INF):
            _check_step(error, dt)
        p = self.params
        proportional = p.kp * error
        if abs(error) < p.integrator_threshold:
            low = -VOLTS_LIMIT - proportional
            high = VOLTS_LIMIT - proportional
            ui = self._integral_volts
            candidate = ui + p.ki * error * dt
            self._integral_volts = min(max(candidate, min(low, ui)), max(high, ui))
        volts, raised = apply_motor_speed_threshold(
            proportional + self._integral_volts, error, p.motor_speed_threshold
        )
        volts, clamped = clamp_volts(volts)
        return _new_output(ControlOutput, (volts, p.kp, clamped, raised, self._integral_volts))

    def reset(self) -> None:
        """Zero the integrator."""
        self._integral_volts = 0.0


class LoadCompensatedLaw:
    """``load_compensated``: switched gain, switched integrator and two feed-forwards.

    ``u = Kp(e) e + u_i + (r' + v_rev + q) / K_v`` [V]. ``Kp`` is the switched gain (4.2);
    ``u_i`` integrates ``ki e`` only while ``|e| < integrator_threshold``, with the clamping
    anti-windup of :class:`NonlinearPILaw` (D 7.2); ``r'`` is the reference's speed, its
    change over the tick (:meth:`on_reference`), fed forward only while that changes by
    less than ``reference_acceleration`` (a step has no speed); ``v_rev`` feeds
    ``reversal_travel`` forward over ``reversal_time`` each time ``r'`` changes sign
    (not under a measured load);
    ``q = xi (p1 - p2) / A`` is the load speed lost to the pump's cross-port leakage at the
    low-pass filtered measured pressure difference (:meth:`on_pressure`; 0 until one
    arrives), fed only under load. Under load, errors within ``error_deadband`` count as
    zero; there, with the sensor, ``u_i`` instead drives the measured pressure to the middle
    of the friction band between the breakaway pressures seen up and down (time constants
    ``hold_time``, ``centring_time``), so a load that landed stays. Under load near the
    target the demand never falls below ``pump_floor`` of the leakage balance; tracking a
    reference no faster than ``tracking_floor_speed`` times the leak's own load speed, not
    below ``tracking_floor`` of the leakage feed-forward (the pump does not reverse). Without a
    load (the filtered pressure below ``load_pressure``) the law near the target is the
    switched-gain law. Derivation: ``docs/beyond-load.md``.
    """

    name = 'load_compensated'

    def __init__(self, params: LoadCompensatedParameters | None = None) -> None:
        self.params = params or LoadCompensatedParameters()
        self._inner = self.params.kp + self.params.switched_gain
        self._leak_per_pa = self.params.cross_port_leakage / self.params.area
        self._sensor = self.params.pressure_sensor == 'used'
        self._pressure = 0.0
        self._rate_filters = [0.0, 0.0]
        self._pressure_measured = False
        self.reset()

    def reset(self) -> None:
        """Zero the integrator and forget the reference (the measured pressure is kept)."""
        self._integral_volts = 0.0
        self._reference = math.nan
        self._reference_step = math.nan
        self._reference_speed = 0.0
        self._reversal_left = 0.0
        self._pending_reference = math.nan
        self._pending_pressure = math.nan
        self._position = math.nan
        self._still = 0.0
        self._motion = 0.0
        self._breakaway = {1.0: math.nan, -1.0: math.nan}
        self._pressure_now = 0.0
        self._pressure_before = 0.0

    @property
    def integral_volts(self) -> float:
        """Integrator contribution ``u_i`` [V]."""
        return self._integral_volts

    @property
    def pressure_rate(self) -> float:
        """Estimated rate of change of the measured pressure difference [Pa/s]."""
        fast, slow = self._rate_filters
        return (fast - slow) / (2.0 * self.params.pressure_rate_time)

    def on_reference(self, reference: float) -> None:
        """Take this tick's reference [m]; :meth:`update` turns its change into a speed."""
        self._pending_reference = reference

    def on_pressure(self, pressure_difference: float) -> None:
        """Take a measured chamber pressure difference ``p1 - p2`` [Pa] for the next update.

        With ``pressure_sensor='ignored'`` the reading is checked and dropped: the law acts
        as without the sensor (no leakage feed-forward, the integrator always near the
        target).
        """
        if not -_INF < pressure_difference < _INF:
            raise ValueError(f'pressure difference must be finite, got {pressure_difference}')
        if self._sensor:
            self._pending_pressure = pressure_difference

    def gain(self, error: float) -> float:
        """Return ``kp`` for ``|e| >= switched_gain_threshold``, else the raised gain."""
        if abs(error) >= self.params.switched_gain_threshold:
            return self.params.kp
        return self._inner

    def _track_breakaways(self, position: float, dt: float) -> None:
        """Follow the load's stops and breakaways, and the pressure at each breakaway.

        The load rests while it stays within one encoder count of where it stopped; leaving
        that after ``still_time`` is a breakaway, and the pressure just before it is the
        breakaway pressure of that direction (``+1``: up). A stop after motion takes the
        pressure there as that direction's breakaway until one is measured.
        """
        p = self.params
        if abs(position - self._position) <= _ONE_COUNT:
            was_still = self._still >= p.still_time
            self._still += dt
            if (not was_still and self._still >= p.still_time and self._motion != 0.0
                    and math.isnan(self._breakaway[self._motion])):
                self._set_breakaway(self._motion, self._pressure_now)
            return
        if not math.isnan(self._position):
            direction = 1.0 if position > self._position else -1.0
            if self._still >= p.still_time:
                self._set_breakaway(direction, self._pressure_before)
            self._motion = direction
        self._position = position
        self._still = 0.0

    def _set_breakaway(self, direction: float, pressure: float) -> None:
        """Take ``pressure`` as the breakaway in ``direction``; drop a contradicting other."""
        self._breakaway[direction] = pressure
        if direction * (pressure - self._breakaway[-direction]) <= 0.0:
            self._breakaway[-direction] = math.nan

    def _band_centre(self) -> float:
        """Return the middle of the friction band [Pa], NaN while no breakaway is known.

        A breakaway not yet measured is taken ``friction_band`` from the other one.
        """
        up, down = self._breakaway[1.0], self._breakaway[-1.0]
        if math.isnan(up):
            up = down + self.params.friction_band
        if math.isnan(down):
            down = up - self.params.friction_band
        return 0.5 * (up + down)

    def _take_reference(self, dt: float) -> None:
        reference, self._pending_reference = self._pending_reference, math.nan
        if math.isnan(reference):
            return
        if dt > 0.0 and not math.isnan(self._reference):
            step = reference - self._reference
            previous, self._reference_step = self._reference_step, step
            smooth = abs(step - previous) <= self.params.reference_acceleration * dt * dt
            speed = step / dt if smooth else 0.0
            if speed * self._reference_speed < 0.0:
                self._reversal_left = math.copysign(self.params.reversal_travel, speed)
            self._reference_speed = speed
        self._reference = reference

    def _take_pressure(self, dt: float) -> None:
        reading, self._pending_pressure = self._pending_pressure, math.nan
        if math.isnan(reading):
            return
        if not self._pressure_measured:
            self._pressure = reading
            self._rate_filters = [reading, reading]
            self._pressure_measured = True
            return
        self._pressure = _low_pass(self._pressure, reading, dt, self.params.pressure_filter_time)
        rate_time = self.params.pressure_rate_time
        self._rate_filters = [_low_pass(value, reading, dt, time_constant) for value, time_constant
                              in zip(self._rate_filters, (rate_time, 3.0 * rate_time),
                                     strict=True)]

    def _tracking_floor(self, leak: float) -> float:
        """Return the smallest demand [V] (its sign: the load's) while tracking, else 0.

        ``leak`` is the fed-forward leakage speed [m/s]. Under load the leakage alone moves
        the load towards the spring at ``|leak|``; while the reference moves no faster than
        ``tracking_floor_speed`` times that, the pump is kept turning against the load.
        """
        speed = abs(self._reference_speed)
        if speed == 0.0 or speed > self.params.tracking_floor_speed * abs(leak):
            return 0.0
        return self.params.tracking_floor * leak / self.params.velocity_gain

    def update(self, error: float, dt: float) -> ControlOutput:
        """Integrate (near the target or tracking); return the demand for ``error`` [m]."""
        if not (-_INF < error < _INF and 0.0 <= dt < _INF):
            _check_step(error, dt)
        p = self.params
        self._take_reference(dt)
        self._take_pressure(dt)
        raw_error = error
        if self._sensor:
            self._pressure_before = self._pressure_now
            fast = self._rate_filters[0]
            self._pressure_now = fast + self.pressure_rate * p.pressure_rate_time
            if self._reference_speed == 0.0 and not math.isnan(self._reference):
                self._track_breakaways(self._reference - error, dt)
        gain = self.gain(error)
        loaded = not self._pressure_measured or abs(self._pressure) >= p.load_pressure
        # A load held: with readings, the filtered |p1 - p2| is at least load_pressure;
        # without, the integrator holds at least the leakage demand at that pressure.
        held = loaded if self._pressure_measured else (
            abs(self._integral_volts) * p.velocity_gain >= self._leak_per_pa * p.load_pressure)
        if abs(error) <= p.error_deadband and held:
            error = 0.0
        proportional = gain * error
        inside = error != 0.0 and (abs(error) < p.integrator_threshold and loaded
                                   or self._reference_speed != 0.0)
        reversal = 0.0
        if self._reversal_left != 0.0 and dt > 0.0:
            rate = p.reversal_travel / p.reversal_time * dt
            travel = math.copysign(min(abs(self._reversal_left), rate), self._reversal_left)
            self._reversal_left -= travel
            reversal = travel / dt
        leak = self._leak_per_pa * self._pressure if loaded else 0.0
        tracking_floor = self._tracking_floor(leak)
        if leak != 0.0:
            reversal = 0.0  # the leak and the pump's breakaway turn the friction round
        feedforward = (self._reference_speed + reversal + leak) \
            / p.velocity_gain
        if (error == 0.0 and p.hold_time > 0.0 and self._pressure_measured and loaded
                and self._reference_speed == 0.0):
            centre = self._band_centre()
            rate = 0.0
            if p.centring_time > 0.0 and not math.isnan(centre):
                rate = min(max((centre - self._pressure_now) / p.centring_time,
                               -p.centring_rate), p.centring_rate)
            self._integral_volts += (rate - self.pressure_rate) / (p.pressure_gain
                                                                   * p.hold_time) * dt
        elif inside:
            fixed = proportional + feedforward
            ui = self._integral_volts
            candidate = ui + p.ki * error * dt
            self._integral_volts = min(max(candidate, min(-VOLTS_LIMIT - fixed, ui)),
                                       max(VOLTS_LIMIT - fixed, ui))
            if (fixed + self._integral_volts - tracking_floor) * tracking_floor < 0.0:
                self._integral_volts = ui  # held at the tracking floor: no windup
        volts = proportional + self._integral_volts + feedforward
        if (loaded and self._reference_speed == 0.0 and p.pump_floor > 0.0
                and abs(raw_error) < p.integrator_threshold):
            floor = p.pump_floor * (self._integral_volts + leak / p.velocity_gain)
            if (volts - floor) * floor < 0.0:
                volts = floor
        if (volts - tracking_floor) * tracking_floor < 0.0:
            volts = tracking_floor
        volts, raised = apply_motor_speed_threshold(volts, error, p.motor_speed_threshold)
        volts, clamped = clamp_volts(volts)
        return _new_output(ControlOutput, (volts, gain, clamped, raised,
                                           self._integral_volts + feedforward))


class ControlLaw(Protocol):
    """Interface shared by the laws."""

    name: str

    def gain(self, error: float) -> float:
        """Return the proportional gain [V/m] at ``error`` [m]."""
        ...

    def update(self, error: float, dt: float) -> ControlOutput:
        """Return the demand for ``error`` [m] after ``dt`` [s] since the previous update."""
        ...

    def reset(self) -> None:
        """Forget internal state."""
        ...


_LAWS: dict[str, tuple[type, type]] = {
    'proportional': (ProportionalLaw, ProportionalParameters),
    'switched_gain': (SwitchedGainLaw, SwitchedGainParameters),
    'fuzzy': (FuzzyLaw, FuzzyParameters),
    'nonlinear_pi': (NonlinearPILaw, NonlinearPIParameters),
    'load_compensated': (LoadCompensatedLaw, LoadCompensatedParameters),
}
LAW_NAMES: tuple[str, ...] = tuple(_LAWS)
"""Names accepted by :func:`make_law`."""


def _law_entry(name: str) -> tuple[type, type]:
    if name not in _LAWS:
        raise ValueError(f'unknown control law {name!r}, expected one of {list(LAW_NAMES)}')
    return _LAWS[name]


def parameter_specs(name: str) -> tuple[ParameterSpec, ...]:
    """Return the parameters of law ``name`` with description, range, default and unit."""
    _, params_type = _law_entry(name)
    return tuple(
        ParameterSpec(
            f.name, f.metadata['description'], f.default, f.metadata['minimum'],
            f.metadata['maximum'], f.metadata['unit'],
        )
        for f in fields(params_type)
    )


def make_law(name: str, **params: float | str) -> ControlLaw:
    """Build law ``name`` from keyword parameters (see :func:`parameter_specs`)."""
    law_type, params_type = _law_entry(name)
    known = [f.name for f in fields(params_type)]
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ValueError(f'unknown parameter(s) {unknown} for law {name!r}, expected {known}')
    return law_type(params_type(**params))
