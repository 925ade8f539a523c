"""``linear_model``: the linear analysis of the EHA printed beside the thesis, with plots."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import control as ct
import numpy as np

from eha_sim.plant.linear import (
    APPENDIX_D_GV_DENOMINATOR_S,
    PAPER_MARGINS,
    LinearParameters,
    check_kp,
    flow_disturbance_steady_state_error,
    flow_disturbance_tf,
    force_disturbance_steady_state_error,
    force_disturbance_tf,
    hydraulic_constants,
    hydraulic_tf,
    identified_velocity_models,
    loop_margins,
    motor_pump_tf,
    open_loop_tf,
    step_metrics,
    step_response,
    theoretical_velocity_tf,
)


def _factors(roots: np.ndarray) -> list[str]:
    """Format roots as real factors ``(s + a)`` and quadratics ``(s^2 + b s + c)``."""
    out = []
    for root in sorted(roots, key=lambda r: (abs(r), r.imag)):
        if abs(root.imag) < 1e-9 * max(abs(root), 1.0):
            out.append('s' if root == 0 else f'(s + {-root.real:.4g})')
        elif root.imag > 0:
            out.append(f'(s^2 + {-2 * root.real:.4g} s + {abs(root) ** 2:.4g})')
    return out


def _pole_zero_form(tf: ct.TransferFunction) -> str:
    num = np.trim_zeros(np.atleast_1d(np.squeeze(tf.num[0][0])), 'f')
    den = np.trim_zeros(np.atleast_1d(np.squeeze(tf.den[0][0])), 'f')
    gain = num[0] / den[0]
    return (f'{gain:.4g} {" ".join(_factors(np.roots(num)))} / '
            f'[{" ".join(_factors(np.roots(den)))}]')


def _plot_bode(params: LinearParameters, gains: list[float], path: Path) -> None:
    import matplotlib.pyplot as plt

    omega = np.logspace(-1, 3.5, 2000)
    fig, (ax_mag, ax_ph) = plt.subplots(2, 1, sharex=True, figsize=(8, 7))
    for kp in gains:
        resp = ct.frequency_response(open_loop_tf(params, kp), omega)
        mag_db = 20 * np.log10(resp.magnitude)
        phase = np.degrees(np.unwrap(resp.phase))
        margins = loop_margins(params, kp)
        (line,) = ax_mag.semilogx(omega, mag_db, label=f'Kp = {kp:g}')
        ax_ph.semilogx(omega, phase, color=line.get_color())
        colour = line.get_color()
        ax_mag.axvline(margins.gain_crossover, color=colour, ls=':')
        ax_ph.axvline(margins.phase_crossover, color=colour, ls=':')
        ax_mag.vlines(margins.phase_crossover, -margins.gain_margin_db, 0, color=colour, lw=3)
        ax_ph.vlines(margins.gain_crossover, -180, -180 + margins.phase_margin_deg,
                     color=colour, lw=3)
        ax_mag.annotate(f'GM {margins.gain_margin_db:.1f} dB',
                        (margins.phase_crossover, -margins.gain_margin_db),
                        color=colour, xytext=(5, -12), textcoords='offset points')
        ax_ph.annotate(f'PM {margins.phase_margin_deg:.1f} deg',
                       (margins.gain_crossover, -180 + margins.phase_margin_deg),
                       color=colour, xytext=(5, 5), textcoords='offset points')
    ax_mag.axhline(0, color='k', lw=0.5)
    ax_ph.axhline(-180, color='k', lw=0.5)
    ax_mag.set_ylabel('|Kp Dp G_V G_H| (dB)')
    ax_ph.set_ylabel('phase (deg)')
    ax_ph.set_xlabel('frequency (rad/s)')
    ax_mag.set_title('EHA open loop with margins (appendix D 7.3)')
    ax_mag.legend()
    for ax in (ax_mag, ax_ph):
        ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_step(responses: dict[float, tuple[np.ndarray, np.ndarray]], step: float,
               path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for kp, (time, position) in responses.items():
        ax.plot(time, position * 1e3, label=f'Kp = {kp:g}')
    ax.axhline(step * 1e3, color='k', lw=0.5, ls='--')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('position (mm)')
    ax.set_title(f'Linear EHA response to a {step * 1e3:g} mm step (thesis Fig. 4.1)')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_identified(params: LinearParameters, path: Path) -> None:
    import matplotlib.pyplot as plt

    hertz = np.linspace(1.0, 500.0, 1000)
    omega = 2 * np.pi * hertz
    fig, ax = plt.subplots(figsize=(8, 5))
    for voltage, model in identified_velocity_models().items():
        label = '1.0-0.35 V' if voltage == 0.35 else f'{voltage:.2f} V'
        mag = ct.frequency_response(model, omega).magnitude
        ax.semilogx(hertz, 20 * np.log10(mag), label=label)
    mag = ct.frequency_response(theoretical_velocity_tf(params), omega).magnitude
    ax.semilogx(hertz, 20 * np.log10(mag), 'k--', label='theory s Dp G_V G_H')
    ax.set_xlabel('frequency (Hz)')
    ax.set_ylabel('|Xdot/U| (dB re 1 m/s/V)')
    ax.set_title('Identified velocity models, appendix E Table 1 (Fig. 11)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Print the linear analysis and write Bode, step and identified-model plots."""
    parser = argparse.ArgumentParser(prog='linear_model',
                                     description='Linear analysis of the EHA.')
    parser.add_argument('--out', type=Path, default=Path(), help='directory for the PNG plots')
    parser.add_argument('--kp', type=float, action='append',
                        help='outer-loop proportional gain (V/m); repeatable, '
                             'default 585 and 3585')
    args = parser.parse_args(argv)
    gains = args.kp or [585.0, 3585.0]
    for kp in gains:
        check_kp(kp)

    import matplotlib

    matplotlib.use('Agg')

    params = LinearParameters()
    variant = LinearParameters(gv_denominator_s=APPENDIX_D_GV_DENOMINATOR_S)
    hc = hydraulic_constants(params)
    print('Linear EHA model (Table 2.1)')
    print(f'  kappa_h  = {hc.kappa_h:.6g} 1/m^2')
    print(f'  zeta_h   = {hc.zeta_h:.6g}')
    print(f'  omega_nh = {hc.omega_nh:.6g} rad/s')
    print(f'\nG_V (c1 = {params.gv_denominator_s:g}):{motor_pump_tf(params)}')
    for label, p in (('appendix E', params), ('appendix D', variant)):
        roots = motor_pump_tf(p).poles()
        print(f'  G_V poles, c1 = {p.gv_denominator_s:g} ({label}): '
              f'{np.array2string(roots, precision=2)} -> {" ".join(_factors(roots))}')
    print('  appendix E Eq. 4 prints (s^2 + 183.6 s + 1.73e4)')
    print(f'\nG_H = X/(Dp omega_p + Q_dis):{hydraulic_tf(params)}')
    dp_gh = ct.tf(params.pump_displacement * hydraulic_tf(params), name='Dp_G_H',
                  inputs='omega_p', outputs='x')
    print(f'Dp G_H = X/omega_p (appendix E Eq. 3: 29.42 / (s^3 + 39.04 s^2 + 8.783e4 s)):'
          f'{dp_gh}')
    dp_gv_gh = params.pump_displacement * motor_pump_tf(params) * hydraulic_tf(params)
    print(f'X/U = Dp G_V G_H = {_pole_zero_form(dp_gv_gh)}')
    print('  appendix E Eq. 4: 1.414e+05 (s + 145.9) / '
          '[s (s^2 + 183.6 s + 1.73e4) (s^2 + 39.04 s + 8.783e4)]')

    print('\nSteady-state displacement (final value theorem | Eq. 2.7/2.8 | paper)')
    print(f'  {"Kp":>7}  {"Q_dis 1e-7 m^3/s (um)":>28}  {"F_dis 1000 N (um)":>26}')
    for kp in gains:
        q_fvt = 1e-7 * ct.dcgain(flow_disturbance_tf(params, kp)) * 1e6
        q_cf = flow_disturbance_steady_state_error(params, kp, 1e-7) * 1e6
        f_fvt = 1000.0 * ct.dcgain(force_disturbance_tf(params, kp)) * 1e6
        f_cf = force_disturbance_steady_state_error(params, kp, 1000.0) * 1e6
        paper = '24.9' if kp == 585 else '-'
        paper_f = '74' if kp == 585 else '-'
        print(f'  {kp:7g}  {q_fvt:8.3f} | {q_cf:8.3f} | {paper:>4}  '
              f'{f_fvt:8.3f} | {f_cf:8.3f} | {paper_f:>3}')

    print('\nMargins of Kp Dp G_V G_H (ours c1=1.061e-2 | c1=1.016e-2 | paper)')
    print(f'  {"Kp":>7}  {"GM (dB)":>24}  {"PM (deg)":>24}  {"w_pc":>8}  {"w_gc":>8}',)
    for kp in gains:
        m, mv = loop_margins(params, kp), loop_margins(variant, kp)
        gm_paper, pm_paper = (f'{v:g}' for v in PAPER_MARGINS[kp]) if kp in PAPER_MARGINS \
            else ('-', '-')
        print(f'  {kp:7g}  {m.gain_margin_db:6.2f} | {mv.gain_margin_db:6.2f} | {gm_paper:>4}  '
              f'{m.phase_margin_deg:6.2f} | {mv.phase_margin_deg:6.2f} | {pm_paper:>4}  '
              f'{m.phase_crossover:8.2f}  {m.gain_crossover:8.2f}')

    step = 0.01
    print(f'\n{step * 1e3:g} mm step response (paper, experiment: ~0.3 s rise, ~0.6 s settle, '
          'no overshoot at Kp 585)')
    print(f'  {"Kp":>7}  {"rise (s)":>9}  {"settle 2% (s)":>13}  {"overshoot (%)":>13}',)
    responses = {}
    for kp in gains:
        responses[kp] = step_response(params, kp, step=step)
        sm = step_metrics(*responses[kp], step=step)
        print(f'  {kp:7g}  {sm.rise_time:9.4f}  {sm.settling_time:13.4f}  '
              f'{sm.overshoot:13.3f}')

    print('\nIdentified velocity models Xdot/U, appendix E Table 1 (DC gain m/s/V)')
    for voltage, model in identified_velocity_models().items():
        label = '1.0-0.35' if voltage == 0.35 else f'{voltage:.2f}'
        print(f'  {label:>8} V  {ct.dcgain(model):.5f}')
    print(f'  theory s Dp G_V G_H  {ct.dcgain(theoretical_velocity_tf(params)):.5f}'
          ' (appendix E section 5 measured 0.0136)')

    args.out.mkdir(parents=True, exist_ok=True)
    paths = (args.out / 'linear_bode.png', args.out / 'linear_step.png',
             args.out / 'identified_velocity_bode.png')
    _plot_bode(params, gains, paths[0])
    _plot_step(responses, step, paths[1])
    _plot_identified(params, paths[2])
    print('\nwrote ' + ', '.join(str(p) for p in paths))
    return 0


if __name__ == '__main__':
    sys.exit(main())
