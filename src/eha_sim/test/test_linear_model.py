import control as ct
import numpy as np
import pytest
import scipy.optimize
import scipy.signal

from eha_sim.campaign.linear_analysis import main
from eha_sim.plant.linear import (
    APPENDIX_D_GV_DENOMINATOR_S,
    LinearParameters,
    closed_loop_tf,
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

P = LinearParameters()

# Table 2.1 written out again, so the tests do not depend on the dataclass defaults.
A, B, DP, L, M, V0, BETA, XI, KV = (5.05e-4, 760.0, 1.6925e-7, 2e-15, 20.0, 6.1e-5, 2.1e8,
                                    1.5e-13, 40.55)


def sig(value, digits=4):
    """Round to the number of significant digits the thesis prints."""
    return float(f'{value:.{digits - 1}e}')


def coefficients(tf):
    """Return numerator and denominator normalised to a monic denominator."""
    num = np.trim_zeros(np.atleast_1d(np.squeeze(tf.num[0][0])), 'f')
    den = np.trim_zeros(np.atleast_1d(np.squeeze(tf.den[0][0])), 'f')
    return num / den[0], den / den[0]


def test_hydraulic_constants_match_hand_formulas():
    hc = hydraulic_constants(P)
    leak = 2 * XI + L
    omega = np.sqrt((2 * BETA * A**2 + leak * BETA * B) / (M * V0))
    assert hc.omega_nh == pytest.approx(omega, rel=1e-12)
    assert hc.kappa_h == pytest.approx(2 * A / (2 * A**2 + leak * B), rel=1e-12)
    assert hc.zeta_h == pytest.approx(B / (2 * M * omega) + leak * BETA / (2 * V0 * omega),
                                      rel=1e-12)
    # kappa_h omega_nh^2 collapses to 2 beta_e A / (M V0) (appendix E Eq. 2 numerator / Dp).
    assert hc.kappa_h * hc.omega_nh**2 == pytest.approx(2 * BETA * A / (M * V0), rel=1e-12)


def test_dp_gh_matches_appendix_e_eq3_digits():
    num, den = coefficients(P.pump_displacement * hydraulic_tf(P))
    assert [sig(c) for c in num] == [29.42]
    assert [sig(c) for c in den[1:3]] == [39.04, 8.783e4]
    assert den[0] == 1.0 and den[3] == 0.0


def test_gv_c1_choice_reproduces_appendix_e_eq4():
    def quadratic(params):
        _, den = coefficients(motor_pump_tf(params))
        return den[1], den[2]

    b, c = quadratic(P)
    assert (sig(b), sig(c, 3)) == (183.6, 1.73e4)
    b_d, _ = quadratic(LinearParameters(gv_denominator_s=APPENDIX_D_GV_DENOMINATOR_S))
    assert sig(b_d) != 183.6

    # Whole pole-zero form of appendix E Eq. 4.
    x_u = P.pump_displacement * motor_pump_tf(P) * hydraulic_tf(P)
    assert x_u.zeros() == pytest.approx([-145.9], abs=0.05)
    num, _ = coefficients(x_u)
    assert num[0] == pytest.approx(141400, rel=1e-3)
    poles = np.sort_complex(x_u.poles())
    expected = np.sort_complex(np.concatenate(
        [[0.0], np.roots([1, 183.6, 1.73e4]), np.roots([1, 39.04, 8.783e4])]))
    np.testing.assert_allclose(poles, expected, atol=0.1)


def fig4_block_diagram(kp):
    """Appendix D Fig. 4 assembled from Eqs. 1, 2, 4 and 6 with python-control."""
    s = ct.tf('s')
    controller = ct.tf(kp, 1, inputs='e', outputs='u')
    motor = ct.tf([0.2779, KV], [5.780e-5, 1.061e-2, 1], inputs='u', outputs='w')
    pump = ct.tf(DP, 1, inputs='w', outputs='qp')
    chamber = ct.tf(1 / (V0 * s / (2 * BETA) + XI + L / 2), inputs='qnet', outputs='dp')
    load = ct.tf(1, [M, B], inputs='fnet', outputs='v')
    integrator = ct.tf(1, [1, 0], inputs='v', outputs='x')
    rod_flow = ct.tf(A, 1, inputs='v', outputs='qrod')
    piston = ct.tf(A, 1, inputs='dp', outputs='fp')
    blocks = [
        controller, motor, pump, chamber, load, integrator, rod_flow, piston,
        ct.summing_junction(['xd', '-x'], 'e'),
        ct.summing_junction(['qp', 'qdis', '-qrod'], 'qnet'),
        ct.summing_junction(['fp', 'fdis'], 'fnet'),
    ]
    return ct.interconnect(blocks, inputs=['xd', 'qdis', 'fdis'], outputs='x')


@pytest.mark.parametrize('kp', [585.0, 3585.0])
def test_transfer_functions_match_block_diagram(kp):
    plant = fig4_block_diagram(kp)
    omega = np.logspace(-1, 3.5, 60)
    for column, tf in enumerate((closed_loop_tf(P, kp), flow_disturbance_tf(P, kp),
                                 force_disturbance_tf(P, kp))):
        reference = ct.frequency_response(plant[0, column], omega).complex
        np.testing.assert_allclose(ct.frequency_response(tf, omega).complex, reference,
                                   rtol=1e-6)


def test_hydraulic_tf_matches_block_diagram_without_controller():
    s = ct.tf('s')
    chamber = 1 / (V0 * s / (2 * BETA) + XI + L / 2)
    load = 1 / (s * (M * s + B))
    reference = ct.feedback(chamber * A * load, A * s)
    omega = np.logspace(-1, 3.5, 40)
    np.testing.assert_allclose(ct.frequency_response(hydraulic_tf(P), omega).complex,
                               ct.frequency_response(reference, omega).complex, rtol=1e-8)


def test_flow_disturbance_steady_state_eq11():
    fvt = 1e-7 * ct.dcgain(flow_disturbance_tf(P, 585.0))
    closed = flow_disturbance_steady_state_error(P, 585.0, 1e-7)
    assert fvt == pytest.approx(closed, rel=1e-9)
    assert round(closed * 1e6, 1) == 24.9
    assert DP * KV == pytest.approx(6.863e-6, rel=1e-4)


def test_force_disturbance_steady_state_eq15():
    fvt = 1000.0 * ct.dcgain(force_disturbance_tf(P, 585.0))
    closed = force_disturbance_steady_state_error(P, 585.0, 1000.0)
    assert fvt == pytest.approx(closed, rel=1e-9)
    assert round(closed * 1e6) == 74
    assert 2 * A * DP * KV / (2 * XI + L) == pytest.approx(22950, rel=1e-3)


def scipy_margins(tf):
    """Margins from scipy.signal.freqs crossings refined with brentq."""
    num, den = coefficients(tf)
    omega = np.logspace(-1, 4, 20001)
    _, h = scipy.signal.freqs(num, den, worN=omega)
    grid_phase = np.unwrap(np.angle(h))

    def response(w):
        return scipy.signal.freqs(num, den, worN=[w])[1][0]

    def phase(w):
        wrapped = np.angle(response(w))
        turns = np.round((np.interp(w, omega, grid_phase) - wrapped) / (2 * np.pi))
        return wrapped + 2 * np.pi * turns

    i = np.flatnonzero(np.diff(np.sign(np.abs(h) - 1)))[0]
    w_gc = scipy.optimize.brentq(lambda w: abs(response(w)) - 1, omega[i], omega[i + 1],
                                 xtol=1e-12)
    j = np.flatnonzero(np.diff(np.sign(grid_phase + np.pi)))[0]
    w_pc = scipy.optimize.brentq(lambda w: phase(w) + np.pi, omega[j], omega[j + 1],
                                 xtol=1e-12)
    return (-20 * np.log10(abs(response(w_pc))), 180 + np.degrees(phase(w_gc)), w_pc, w_gc)


@pytest.mark.parametrize(('kp', 'gm', 'pm'), [(585.0, 25.90, 88.07), (3585.0, 10.16, 74.68)])
def test_margins(kp, gm, pm):
    m = loop_margins(P, kp)
    assert m.gain_margin_db == pytest.approx(gm, abs=0.01)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.01)
    # Appendix D 7.3: 26 dB / 88 deg and 10 dB / 76 deg; the gains round to the paper's.
    assert round(m.gain_margin_db) == {585.0: 26, 3585.0: 10}[kp]
    gm_s, pm_s, w_pc, w_gc = scipy_margins(open_loop_tf(P, kp))
    assert m.gain_margin_db == pytest.approx(gm_s, abs=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm_s, abs=1e-6)
    assert m.phase_crossover == pytest.approx(w_pc, rel=1e-6)
    assert m.gain_crossover == pytest.approx(w_gc, rel=1e-6)


def test_appendix_d_c1_gives_paper_phase_margin():
    variant = LinearParameters(gv_denominator_s=APPENDIX_D_GV_DENOMINATOR_S)
    assert round(loop_margins(variant, 585.0).phase_margin_deg) == 88
    assert round(loop_margins(variant, 3585.0).phase_margin_deg) == 76


def test_step_response_fig41_no_overshoot():
    time, position = step_response(P, 585.0)
    assert position.max() <= 0.01 * (1 + 1e-9)
    assert position[-1] == pytest.approx(0.01, rel=1e-4)
    metrics = step_metrics(time, position, 0.01)
    assert metrics.overshoot == 0.0
    # Appendix D 7: ~0.3 s rise and ~0.6 s settling (measured); the linear model is close.
    assert 0.2 < metrics.rise_time < 0.35
    assert 0.35 < metrics.settling_time < 0.65
    # Rise time of the dominant real closed-loop pole: ln(9) / p.
    dominant = max(p.real for p in closed_loop_tf(P, 585.0).poles())
    assert metrics.rise_time == pytest.approx(np.log(9) / -dominant, rel=0.02)


@pytest.mark.parametrize('kp', [585.0, 3585.0])
def test_step_response_matches_scipy(kp):
    time, position = step_response(P, kp)
    num, den = coefficients(closed_loop_tf(P, kp))
    _, y_scipy = scipy.signal.step(scipy.signal.lti(num, den), T=time)
    np.testing.assert_allclose(position, 0.01 * y_scipy, atol=1e-8)


def test_identified_models_dc_gain():
    models = identified_velocity_models()
    assert sorted(models) == [0.10, 0.15, 0.20, 0.25, 0.30, 0.35]
    assert ct.dcgain(models[0.35]) == pytest.approx(187200 * 262.3 / (3.815e4 * 9.532e4))
    # Appendix E section 5: 0.0136 m/s/V over most of the range; theory gives Dp kappa_v kappa_h.
    assert ct.dcgain(models[0.35]) == pytest.approx(0.0136, rel=0.01)
    theory = ct.dcgain(theoretical_velocity_tf(P))
    assert theory == pytest.approx(DP * KV * hydraulic_constants(P).kappa_h, rel=1e-12)
    assert theory == pytest.approx(0.0136, rel=0.01)
    # Appendix E section 6: -37 dB over most of the range and -40 dB at 0.1 V.
    assert 20 * np.log10(ct.dcgain(models[0.35])) == pytest.approx(-37, abs=0.5)
    assert 20 * np.log10(ct.dcgain(models[0.10])) == pytest.approx(-40, abs=2)


def test_identified_model_factors():
    model = identified_velocity_models()[0.30]
    assert model.zeros() == pytest.approx([-87.55])
    np.testing.assert_allclose(np.sort_complex(model.poles()), np.sort_complex(
        np.concatenate([[-51.77], np.roots([1, 117.6, 3.364e4])])), rtol=1e-12)


@pytest.mark.parametrize(('name', 'value'), [('mass', 0.0), ('area', -1.0),
                                             ('leakage', -1e-15), ('friction', np.nan)])
def test_parameter_validation(name, value):
    with pytest.raises(ValueError, match=name):
        LinearParameters(**{name: value})


def test_kp_validation():
    with pytest.raises(ValueError, match='kp'):
        closed_loop_tf(P, -1.0)


def test_cli_writes_plots(tmp_path, capsys):
    assert main(['--out', str(tmp_path), '--kp', '585', '--kp', '3585']) == 0
    printed = capsys.readouterr().out
    assert '24.907' in printed and '74.475' in printed
    for name in ('linear_bode.png', 'linear_step.png', 'identified_velocity_bode.png'):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000
