"""Tests of appendix E's identification against python-control, scipy and the paper."""

from __future__ import annotations

import math
from dataclasses import replace

import control as ct
import numpy as np
import pytest
import scipy.signal

from eha_sim.campaign.identification import (
    MAGNITUDES,
    QUICK_MAGNITUDES,
    IdentificationSettings,
    bode_summary,
    dac_output,
    dc_gain,
    etfe,
    identify_magnitude,
    model_gain_db,
    run_open_loop,
    swept_sine,
    table1_band,
)
from eha_sim.campaign.identify import main
from eha_sim.plant.linear import LinearParameters, theoretical_velocity_tf
from eha_sim.plant.model import PlantParameters

# A linear plant: no friction (load or motor), no deadband, no tooth dips, no ripple.
LINEAR = PlantParameters(coulomb_friction=0.0, static_friction=0.0, tooth_dip_compliance=0.0,
                         pump_flow_ripple=0.0, motor_deadband=0.0, motor_static_friction=0.0,
                         motor_coulomb_friction=0.0, motor_low_speed_voltage=0.0,
                         static_friction_spread_run=0.0, static_friction_spread_event=0.0)
# Noise off (digital input), sweep 1-200 Hz as --quick.
SETTINGS = IdentificationSettings(input_mode='digital', last_frequency=200.0)
# Table 2.1: Dp Km / A (m/s/V), the linear plant's DC velocity gain.
DC_GAIN = 1.6925e-7 * 40.55 / 5.05e-4


def theory() -> ct.TransferFunction:
    p = LINEAR
    return theoretical_velocity_tf(LinearParameters(
        area=p.area, friction=p.viscous_friction, pump_displacement=p.pump_displacement,
        leakage=p.leakage, mass=p.mass, volume=p.volume, bulk_modulus=p.bulk_modulus,
        cross_port_leakage=p.cross_port_leakage, motor_gain=p.motor_gain,
        gv_numerator_s=p.gv_numerator_s, gv_denominator_s2=p.gv_denominator_s2,
        gv_denominator_s=p.gv_denominator_s))


# The experiment's signals.

def test_sweep_is_the_papers_signal() -> None:
    settings = IdentificationSettings()
    u = swept_sine(0.45, settings)
    # Two cycles of each of 1..500 Hz: 2 (1 + 1/2 + ... + 1/500) s = 13.59 s.
    duration = sum(2.0 / f for f in range(1, 501))
    assert u.size * 1e-3 == pytest.approx(duration, abs=1e-3)
    first = u[:2000]  # 1 Hz for two cycles
    assert np.sqrt(np.mean(first ** 2)) == pytest.approx(0.45, rel=1e-6)
    assert np.max(np.abs(u)) == pytest.approx(0.45 * math.sqrt(2), rel=1e-4)
    # Appendix E: 1.0 V to 0.1 V RMS in 0.05 V steps are 19 magnitudes (the paper says 18).
    assert len(MAGNITUDES) == 19
    assert np.allclose(np.diff(MAGNITUDES), 0.05)
    assert (MAGNITUDES[0], MAGNITUDES[-1]) == (0.1, 1.0)


def test_dac_has_12_bit_steps_over_10_volts() -> None:
    settings = IdentificationSettings()
    written = dac_output(np.linspace(-0.3, 0.3, 20001), settings)
    steps = np.diff(np.unique(written))
    assert np.allclose(steps, 20.0 / 4096)
    assert dac_output(np.array([0.002, 12.0, -12.0]), settings).tolist() == \
        [0.0, 10.0 - 20.0 / 4096, -10.0]
    exact = replace(settings, dac_bits=0)
    assert dac_output(np.array([0.002]), exact)[0] == 0.002


def test_record_is_the_encoder_position_and_its_difference() -> None:
    settings = replace(SETTINGS, encoder_resolution=1e-6)
    record = run_open_loop(LINEAR, np.full(500, 0.5), settings)
    assert np.allclose(record.position / 1e-6, np.round(record.position / 1e-6))
    assert record.position[0] == pytest.approx(LINEAR.stroke / 2, abs=1e-6)
    assert record.velocity[0] == 0.0
    # 1 um / 1 ms: the velocity resolution is 1 mm/s (appendix E section 4).
    assert np.allclose(record.velocity / 1e-3, np.round(record.velocity / 1e-3))
    assert np.mean(record.velocity[200:]) == pytest.approx(0.5 * DC_GAIN, rel=0.01)


def test_run_into_an_end_stop_is_refused() -> None:
    with pytest.raises(RuntimeError, match='end stop'):
        run_open_loop(LINEAR, np.full(6000, 1.0), SETTINGS)


# The estimator.

def test_etfe_recovers_a_known_digital_filter() -> None:
    b, a = scipy.signal.butter(2, 100.0, fs=1000.0)
    u = np.random.default_rng(1).standard_normal(20000)
    y = scipy.signal.lfilter(b, a, u)
    frequencies, response = etfe(u, y, 1e-3)
    assert frequencies.size == 512
    assert frequencies[0] == pytest.approx(1000 / 1024)
    assert frequencies[-1] == pytest.approx(500.0)
    _, reference = scipy.signal.freqz(b, a, worN=frequencies, fs=1000.0)
    band = frequencies <= 300
    error = 20 * np.log10(np.abs(response[band]) / np.abs(reference[band]))
    assert np.max(np.abs(error)) < 0.5


def test_etfe_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match='lag_window'):
        etfe(np.ones(50), np.ones(50), 1e-3, lag_window=100)
    with pytest.raises(ValueError, match='equal length'):
        etfe(np.ones(500), np.ones(400), 1e-3)


def test_linear_plant_etfe_matches_python_control() -> None:
    model = theory()
    fine = identify_magnitude(LINEAR, 1.0, replace(SETTINGS, lag_window=500))
    band = (fine.frequencies >= 2) & (fine.frequencies <= 100)
    reference = model_gain_db(model, fine.frequencies)
    assert np.max(np.abs(fine.gain_db[band] - reference[band])) < 1.5
    # The paper's lag window 100 (about 10 Hz resolution) matches away from the hydraulic
    # resonance (~47 Hz, half-power width ~6 Hz) and flattens the resonance itself.
    paper = identify_magnitude(LINEAR, 1.0, SETTINGS)
    away = band & ((paper.frequencies < 30) | (paper.frequencies > 70))
    assert np.max(np.abs(paper.gain_db[away] - reference[away])) < 1.5
    exact = bode_summary(paper.frequencies, reference)
    assert paper.summary.peak_db < exact.peak_db - 2.0
    assert paper.summary.low_frequency_gain_db == pytest.approx(20 * math.log10(DC_GAIN),
                                                                abs=0.5)


def test_linear_plant_identification_does_not_depend_on_the_magnitude() -> None:
    big = identify_magnitude(LINEAR, 1.0, SETTINGS)
    small = identify_magnitude(LINEAR, 0.1, SETTINGS)
    difference = np.abs(big.gain_db - small.gain_db)
    # Through the 1 um encoder, 0.1 V RMS is resolved up to ~60 Hz (above, its velocity
    # amplitude falls under the 1 mm/s resolution); through the 50 nm ISC3N up to 100 Hz.
    assert np.max(difference[(big.frequencies >= 2) & (big.frequencies <= 60)]) < 0.5
    fine = identify_magnitude(LINEAR, 0.1, replace(SETTINGS, encoder_resolution=50e-9))
    difference = np.abs(big.gain_db - fine.gain_db)
    assert np.max(difference[(big.frequencies >= 2) & (big.frequencies <= 100)]) < 0.5


# DC gain.

@pytest.mark.parametrize('voltage', [-0.5, 0.05, 1.0])
def test_linear_plant_dc_gain_is_dp_km_over_a(voltage: float) -> None:
    result = dc_gain(LINEAR, voltage, SETTINGS)
    assert abs(result.voltage - voltage) <= 10.0 / 4096
    assert result.gain == pytest.approx(DC_GAIN, rel=0.02)
    assert DC_GAIN == pytest.approx(0.01359, rel=1e-3)


def test_dc_gain_refuses_a_voltage_below_the_dac_step() -> None:
    with pytest.raises(ValueError, match='DAQ step'):
        dc_gain(LINEAR, 0.001, SETTINGS)


# Reading a Bode plot.

def test_bode_summary_of_first_and_second_order_lags() -> None:
    hertz = np.linspace(0.5, 200.0, 4000)
    lag = ct.tf([0.0136], [1 / (2 * math.pi * 50.0), 1.0])
    first = bode_summary(hertz, model_gain_db(lag, hertz))
    assert first.low_frequency_gain_db == pytest.approx(20 * math.log10(0.0136), abs=0.05)
    assert first.bandwidth == pytest.approx(50.0, rel=0.01)
    assert not first.underdamped
    zeta, wn = 0.1, 2 * math.pi * 50.0
    resonant = ct.tf([wn ** 2], [1.0, 2 * zeta * wn, wn ** 2])
    second = bode_summary(hertz, model_gain_db(resonant, hertz))
    assert second.underdamped
    assert second.peak_db == pytest.approx(
        -20 * math.log10(2 * zeta * math.sqrt(1 - zeta ** 2)), abs=0.1)
    assert second.peak_frequency == pytest.approx(50.0 * math.sqrt(1 - 2 * zeta ** 2), abs=0.2)


def test_table1_band_of_each_magnitude() -> None:
    assert table1_band(1.0) == 0.35
    assert table1_band(0.35) == 0.35
    assert table1_band(0.30) == 0.30
    assert table1_band(0.12) == 0.10
    assert table1_band(0.05) is None


# Settings and command line.

@pytest.mark.parametrize(('changes', 'name'), [
    ({'sample_time': 0.0}, 'sample_time'),
    ({'last_frequency': 600.0}, 'Nyquist'),
    ({'last_frequency': 0.5}, 'last_frequency'),
    ({'cycles': 1.5}, 'cycles'),
    ({'dac_bits': -1}, 'dac_bits'),
    ({'input_mode': 'serial'}, 'input_mode'),
    ({'encoder_resolution': math.nan}, 'encoder_resolution'),
    ({'dc_max_duration': 0.2}, 'dc_max_duration'),
])
def test_bad_settings_are_named(changes: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        IdentificationSettings(**changes)


def test_cli_quick_writes_plots_and_table(tmp_path, capsys) -> None:
    assert main(['--out', str(tmp_path), '--quick']) == 0
    for name in ('identification_bode.png', 'identification_dc_gain.png'):
        assert (tmp_path / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    table = (tmp_path / 'identification.md').read_text()
    assert table in capsys.readouterr().out
    rows = [line.split('|')[1:-1] for line in table.splitlines()
            if line.startswith('| ') and not line.startswith('| V RMS')
            and not line.startswith('| voltage')]
    sweep = {float(r[0]): r for r in rows if len(r) == 9}
    assert sorted(sweep) == sorted(QUICK_MAGNITUDES)
    # Appendix E: -37 dB at 1.0 V RMS (the DC gain 0.0136 m/s/V is -37.3 dB).
    assert float(sweep[1.0][1]) == pytest.approx(-37.0, abs=1.0)
    assert sum(len(r) == 5 for r in rows) == 6  # the DC-gain voltages of --quick


def test_cli_plant_config_and_voltages(tmp_path) -> None:
    config = tmp_path / 'linear.yaml'
    config.write_text(LINEAR.to_yaml())
    assert main(['--out', str(tmp_path), '--quick', '--plant-config', str(config),
                 '--input-mode', 'digital', '--voltages', '0.5', '--dc-voltages', '0.3']) == 0
    dc_row = [line for line in (tmp_path / 'identification.md').read_text().splitlines()
              if line.startswith('| +0.298')]
    assert len(dc_row) == 1
    assert float(dc_row[0].split('|')[3]) == pytest.approx(DC_GAIN, rel=0.02)


@pytest.mark.parametrize('argv', [['--voltages', '-0.1'], ['--dc-voltages', '0.001'],
                                  ['--encoder-resolution', '0'], ['--plant-config', '/no/such']])
def test_cli_bad_arguments_return_2(tmp_path, argv: list[str], capsys) -> None:
    assert main(['--out', str(tmp_path), *argv]) == 2
    assert 'identify:' in capsys.readouterr().err
