"""Linear model of the EHA (thesis section 2.3, appendix D sections 3-7, appendix E).

The block diagram of appendix D Fig. 4: proportional controller ``Kp``, motor/pump ``G_V``,
pump displacement ``Dp`` and hydraulic ``G_H``, with flow and force disturbances; its
transfer functions, steady-state errors, margins and step responses. Where it departs from
the thesis's printings: ``docs/plant-model.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import reduce

import control as ct
import numpy as np

#: Margins stated in appendix D section 7.3, Kp -> (gain margin dB, phase margin deg).
PAPER_MARGINS: dict[float, tuple[float, float]] = {585.0: (26.0, 88.0), 3585.0: (10.0, 76.0)}

#: ``c1`` of ``G_V`` as printed in appendix D Eq. 2 (appendix E Eq. 1 prints 1.061e-2).
APPENDIX_D_GV_DENOMINATOR_S = 1.016e-2

_NONNEGATIVE = ('leakage', 'cross_port_leakage')


@dataclass(frozen=True)
class LinearParameters:
    """Parameters of the linear EHA model, Table 2.1 (SI units).

    ``G_V(s) = (gv_numerator_s s + motor_gain) / (gv_denominator_s2 s^2 + gv_denominator_s s
    + 1)``. ``gv_denominator_s`` defaults to appendix E Eq. 1's 1.061e-2, which reproduces
    appendix E Eq. 4's factored denominator; appendix D Eq. 2 prints 1.016e-2, kept as
    ``APPENDIX_D_GV_DENOMINATOR_S`` (``docs/plant-model.md``).
    """

    area: float = 5.05e-4
    """Actuator pressure area ``A`` (m^2)."""
    friction: float = 760.0
    """Coefficient of friction at load ``B`` (N s/m)."""
    pump_displacement: float = 1.6925e-7
    """Pump volumetric displacement ``Dp`` (m^3/rad)."""
    leakage: float = 2e-15
    """Leakage coefficient ``L`` (m^3/s/Pa)."""
    mass: float = 20.0
    """Load mass ``M`` (kg)."""
    volume: float = 6.1e-5
    """Pipe plus mean actuator chamber volumes ``V0`` (m^3)."""
    bulk_modulus: float = 2.1e8
    """Effective bulk modulus of hydraulic oil ``beta_e`` (Pa)."""
    cross_port_leakage: float = 1.5e-13
    """Pump cross-port leakage coefficient ``xi`` (m^3/s/Pa)."""
    motor_gain: float = 40.55
    """Motor gain ``kappa_v = Km`` (rad/s/V), the DC gain of ``G_V``."""
    gv_numerator_s: float = 0.2779
    """``s`` coefficient of the numerator of ``G_V`` (rad/V)."""
    gv_denominator_s2: float = 5.780e-5
    """``s^2`` coefficient of the denominator of ``G_V`` (s^2)."""
    gv_denominator_s: float = 1.061e-2
    """``s`` coefficient ``c1`` of the denominator of ``G_V`` (s)."""

    def __post_init__(self) -> None:
        """Reject non-physical values."""
        for field in fields(self):
            value = getattr(self, field.name)
            if not np.isfinite(value):
                raise ValueError(f'{field.name} must be finite, got {value!r}')
            if field.name in _NONNEGATIVE:
                if value < 0:
                    raise ValueError(f'{field.name} must not be negative, got {value!r}')
            elif value <= 0:
                raise ValueError(f'{field.name} must be positive, got {value!r}')

    @property
    def total_leakage(self) -> float:
        """Leakage term ``2 xi + L`` (m^3/s/Pa)."""
        return 2 * self.cross_port_leakage + self.leakage


@dataclass(frozen=True)
class HydraulicConstants:
    """Hydraulic gain, damping ratio and natural frequency, Eqs. 2.4-2.6."""

    kappa_h: float
    """Hydraulic gain (1/m^2)."""
    zeta_h: float
    """Hydraulic damping ratio (1)."""
    omega_nh: float
    """Hydraulic undamped natural frequency (rad/s)."""


@dataclass(frozen=True)
class Margins:
    """Gain and phase margins of an open loop."""

    gain_margin_db: float
    """Gain margin (dB)."""
    phase_margin_deg: float
    """Phase margin (deg)."""
    phase_crossover: float
    """Frequency where the phase is -180 deg (rad/s)."""
    gain_crossover: float
    """Frequency where the loop gain is 1 (rad/s)."""


@dataclass(frozen=True)
class StepMetrics:
    """Step response characteristics (python-control ``step_info`` definitions)."""

    rise_time: float
    """10 % to 90 % rise time (s)."""
    settling_time: float
    """Time to stay within 2 % of the final value (s)."""
    overshoot: float
    """Peak above the final value (percent)."""


def check_kp(kp: float) -> None:
    """Refuse a gain that is not a positive finite number of V/m."""
    if not (np.isfinite(kp) and kp > 0):
        raise ValueError(f'kp must be a positive finite gain (V/m), got {kp!r}')


def hydraulic_constants(params: LinearParameters) -> HydraulicConstants:
    """Return ``kappa_h``, ``zeta_h`` and ``omega_nh`` (Eqs. 2.4-2.6, appendix D Eq. 7)."""
    a, b, m = params.area, params.friction, params.mass
    beta, v0, leak = params.bulk_modulus, params.volume, params.total_leakage
    omega_nh = float(np.sqrt((2 * beta * a**2 + leak * beta * b) / (m * v0)))
    kappa_h = 2 * a / (2 * a**2 + leak * b)
    zeta_h = b / (2 * m * omega_nh) + leak * beta / (2 * v0 * omega_nh)
    return HydraulicConstants(kappa_h=kappa_h, zeta_h=zeta_h, omega_nh=omega_nh)


def _gv_polynomials(params: LinearParameters) -> tuple[np.ndarray, np.ndarray]:
    num = np.array([params.gv_numerator_s, params.motor_gain])
    den = np.array([params.gv_denominator_s2, params.gv_denominator_s, 1.0])
    return num, den


def _hydraulic_denominator(params: LinearParameters) -> np.ndarray:
    """Return ``s (s^2 + 2 zeta_h omega_nh s + omega_nh^2)``."""
    hc = hydraulic_constants(params)
    return np.array([1.0, 2 * hc.zeta_h * hc.omega_nh, hc.omega_nh**2, 0.0])


def motor_pump_tf(params: LinearParameters) -> ct.TransferFunction:
    """Return ``G_V(s) = omega_p / U`` (rad/s per V), appendix D Eq. 2."""
    num, den = _gv_polynomials(params)
    return ct.tf(num, den, inputs='u', outputs='omega_p', name='G_V')


def hydraulic_tf(params: LinearParameters) -> ct.TransferFunction:
    """Return ``G_H(s) = X / (Dp omega_p + Q_dis)`` (m per m^3/s), appendix D Eq. 7.

    ``Dp G_H`` is appendix E Eq. 2, ``X / omega_p``.
    """
    hc = hydraulic_constants(params)
    return ct.tf([hc.kappa_h * hc.omega_nh**2], _hydraulic_denominator(params),
                 inputs='q', outputs='x', name='G_H')


def open_loop_tf(params: LinearParameters, kp: float) -> ct.TransferFunction:
    """Return the loop ``Kp Dp G_V G_H = X / E`` (m/m) of appendix D Fig. 4."""
    check_kp(kp)
    return kp * params.pump_displacement * motor_pump_tf(params) * hydraulic_tf(params)


def _closed_loop_denominator(params: LinearParameters, kp: float) -> np.ndarray:
    """Return ``[s (s^2 + 2 zeta_h omega_nh s + omega_nh^2) + kappa_h omega_nh^2 Dp G_V Kp]``.

    Multiplied through by the denominator of ``G_V``.
    """
    check_kp(kp)
    hc = hydraulic_constants(params)
    gv_num, gv_den = _gv_polynomials(params)
    loop = hc.kappa_h * hc.omega_nh**2 * params.pump_displacement * kp * gv_num
    return np.polyadd(np.polymul(_hydraulic_denominator(params), gv_den), loop)


def closed_loop_tf(params: LinearParameters, kp: float) -> ct.TransferFunction:
    """Return ``X / X_d`` (Eq. 2.1 with the corrected denominator, appendix D Eq. 17)."""
    hc = hydraulic_constants(params)
    gv_num, _ = _gv_polynomials(params)
    num = hc.kappa_h * hc.omega_nh**2 * params.pump_displacement * kp * gv_num
    return ct.tf(num, _closed_loop_denominator(params, kp),
                 inputs='x_d', outputs='x', name='X/X_d')


def flow_disturbance_tf(params: LinearParameters, kp: float) -> ct.TransferFunction:
    """Return ``X / Q_dis`` (m per m^3/s), Eq. 2.2, appendix D Eq. 9."""
    hc = hydraulic_constants(params)
    _, gv_den = _gv_polynomials(params)
    num = hc.kappa_h * hc.omega_nh**2 * gv_den
    return ct.tf(num, _closed_loop_denominator(params, kp),
                 inputs='q_dis', outputs='x', name='X/Q_dis')


def force_disturbance_tf(params: LinearParameters, kp: float) -> ct.TransferFunction:
    """Return ``X / F_dis`` (m/N), Eq. 2.3, appendix D Eq. 13.

    Eq. 13 multiplied through by ``s + (2 xi + L) beta_e / V0`` and the denominator of
    ``G_V``; its denominator is then the one of Eqs. 9 and 17.
    """
    _, gv_den = _gv_polynomials(params)
    pole = params.total_leakage * params.bulk_modulus / params.volume
    num = np.polymul([1.0 / params.mass, pole / params.mass], gv_den)
    return ct.tf(num, _closed_loop_denominator(params, kp),
                 inputs='f_dis', outputs='x', name='X/F_dis')


def flow_disturbance_steady_state_error(params: LinearParameters, kp: float,
                                        q_dis: float) -> float:
    """Return the steady displacement (m) for a step flow ``q_dis`` (m^3/s), Eq. 2.7.

    ``E_ss = q_dis / (Dp kappa_v Kp)`` (appendix D Eqs. 10-11); positive flow moves the rod
    in the positive direction.
    """
    check_kp(kp)
    return q_dis / (params.pump_displacement * params.motor_gain * kp)


def force_disturbance_steady_state_error(params: LinearParameters, kp: float,
                                         f_dis: float) -> float:
    """Return the steady displacement (m) for a step force ``f_dis`` (N), Eq. 2.8.

    ``E_ss = f_dis (2 xi + L) / (2 A Dp kappa_v Kp)`` (appendix D Eqs. 14-15).
    """
    check_kp(kp)
    return (f_dis * params.total_leakage
            / (2 * params.area * params.pump_displacement * params.motor_gain * kp))


def loop_margins(params: LinearParameters, kp: float) -> Margins:
    """Return gain and phase margins of ``Kp Dp G_V G_H`` (appendix D section 7.3)."""
    gm, pm, w_pc, w_gc = ct.margin(open_loop_tf(params, kp))
    return Margins(gain_margin_db=float(20 * np.log10(gm)), phase_margin_deg=float(pm),
                   phase_crossover=float(w_pc), gain_crossover=float(w_gc))


def step_response(params: LinearParameters, kp: float, step: float = 0.01,
                  duration: float = 1.5, samples: int = 3001) -> tuple[np.ndarray, np.ndarray]:
    """Return time (s) and position (m) of the linear closed loop for a step ``step`` (m).

    With the defaults this is the 10 mm response of thesis Fig. 4.1 / appendix D Fig. 7.
    """
    if not (duration > 0 and samples >= 2):
        raise ValueError(f'need duration > 0 and samples >= 2, got {duration!r}, {samples!r}')
    time = np.linspace(0.0, duration, samples)
    response = ct.step_response(step * closed_loop_tf(params, kp), time)
    return response.time, np.asarray(response.outputs)


def step_metrics(time: np.ndarray, position: np.ndarray, step: float) -> StepMetrics:
    """Return rise time, 2 % settling time and overshoot of a step response to ``step``."""
    info = ct.step_info(position, time, yfinal=step)
    return StepMetrics(rise_time=float(info['RiseTime']),
                       settling_time=float(info['SettlingTime']),
                       overshoot=float(info['Overshoot']))


#: Appendix E Table 1: band lower voltage (V RMS) -> (gain, numerator factors, denominator
#: factors), each factor a polynomial in s. Key 0.35 is the band 1.0-0.35 V.
_TABLE_1: dict[float, tuple[float, list[list[float]], list[list[float]]]] = {
    0.35: (187200.0, [[1.0, 262.3]], [[1.0, 192.2, 3.815e4], [1.0, 70.04, 9.532e4]]),
    0.30: (242.0, [[1.0, 87.55]], [[1.0, 51.77], [1.0, 117.6, 3.364e4]]),
    0.25: (93760.0, [], [[1.0, 141.3], [1.0, 136.5, 5.815e4]]),
    0.20: (240.1, [[1.0, 55.22]], [[1.0, 38.61], [1.0, 207.7, 3.009e4]]),
    0.15: (0.3948, [[1.0, 374.0]], [[1.0, 177.4], [1.0, 78.55]]),
    0.10: (0.4064, [[1.0, 7.0]], [[1.0, 37.91], [1.0, 9.237]]),
}


def identified_velocity_models() -> dict[float, ct.TransferFunction]:
    """Return appendix E Table 1's identified ``Xdot / U`` (m/s per V) by input voltage.

    Keys are RMS input voltages (V); key 0.35 holds the model of the band 1.0-0.35 V.
    """
    models = {}
    for voltage, (gain, zeros, poles) in _TABLE_1.items():
        num = gain * reduce(np.polymul, zeros, np.array([1.0]))
        den = reduce(np.polymul, poles, np.array([1.0]))
        models[voltage] = ct.tf(num, den, inputs='u', outputs='v',
                                name=f'table1_{voltage * 1000:.0f}mV')
    return models


def theoretical_velocity_tf(params: LinearParameters) -> ct.TransferFunction:
    """Return ``Xdot / U = s Dp G_V G_H`` (m/s per V), appendix E Eq. 4 times ``s``."""
    hc = hydraulic_constants(params)
    gv_num, gv_den = _gv_polynomials(params)
    num = hc.kappa_h * hc.omega_nh**2 * params.pump_displacement * gv_num
    den = np.polymul(_hydraulic_denominator(params)[:-1], gv_den)
    return ct.tf(num, den, inputs='u', outputs='v', name='s Dp G_V G_H')
