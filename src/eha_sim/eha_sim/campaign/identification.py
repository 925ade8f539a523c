"""Appendix E's open-loop identification reproduced on the simulated plant.

The swept-sine and constant-voltage experiments of appendix E sections 4-5 run on the plant
as the paper ran them on the rig, the ETFE of each sweep (section 6) and its Bode figures
beside Table 1's identified models; the method and its reading are in docs/campaign.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

import control as ct
import numpy as np
import scipy.signal

from eha_sim.plant.linear import identified_velocity_models
from eha_sim.plant.model import (
    ENCODER_MODULUS,
    RPM_PER_VOLT,
    Plant,
    PlantParameters,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

PAPER_DC_GAIN = 0.0136
"""Open-loop DC gain over most of -1.0..1.0 V (m/s/V), appendix E section 5."""
PAPER_GAIN_DB = -37.0
"""Bode gain from 0.35 V to 1.0 V RMS (dB re 1 m/s/V), appendix E sections 6 and 9."""
PAPER_BANDWIDTH = 55.0
"""Bandwidth from 0.35 V to 1.0 V RMS, underdamped (Hz), appendix E sections 6 and 9."""
PAPER_LOW_GAIN_DB = -40.0
"""Bode gain at 0.1 V RMS (dB re 1 m/s/V), appendix E sections 6 and 9."""
PAPER_LOW_BANDWIDTH = 8.0
"""Bandwidth at 0.1 V RMS, overdamped (Hz), appendix E sections 6 and 9."""
UNDERDAMPED_BAND = 0.35
"""Lowest RMS input (V) of the paper's consistently underdamped band (Table 1's 1.0-0.35 V)."""

MAGNITUDES = tuple(round(0.10 + 0.05 * i, 2) for i in range(19))
"""Sweep RMS magnitudes 0.10, 0.15, ..., 1.00 V (19; the paper says 18)."""
QUICK_MAGNITUDES = (1.0, 0.35, 0.2, 0.1)
"""Magnitudes of ``--quick``: one per behaviour the paper describes."""
QUICK_LAST_FREQUENCY = 200.0
"""Last swept frequency of ``--quick`` (Hz)."""
DC_VOLTAGES = tuple(sorted(
    sign * v for sign in (-1.0, 1.0)
    for v in (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005)))
"""Constant voltages of the DC-gain test (V), -1.0..1.0 V and denser towards 0 V.

0.005 V is the 12-bit DAQ's smallest non-zero output (one 4.88 mV step)."""
QUICK_DC_VOLTAGES = (-1.0, -0.1, -0.01, 0.01, 0.1, 1.0)
"""Constant voltages of ``--quick`` (V)."""
LOW_FREQUENCY_BAND = (1.0, 5.0)
"""Band (Hz) whose mean gain in dB is the low-frequency gain."""
RESONANCE_THRESHOLD_DB = 1.0
"""A peak this far above the low-frequency gain counts as an underdamped resonance (dB)."""


@dataclass(frozen=True)
class IdentificationSettings:
    """How the experiment of appendix E sections 4-6 is run and processed (SI)."""

    sample_time: float = 1e-3
    """DAQ tick: input hold and position sampling period (s), appendix E section 4."""
    first_frequency: float = 1.0
    """First frequency of the swept sine (Hz)."""
    last_frequency: float = 500.0
    """Last frequency of the swept sine (Hz)."""
    frequency_step: float = 1.0
    """Step between the swept frequencies (Hz)."""
    cycles: int = 2
    """Full cycles per frequency."""
    dac_bits: int = 12
    """DAQ output resolution over ``+-dac_range`` (bits); 0 writes the exact voltage."""
    dac_range: float = 10.0
    """DAQ output range +- (V)."""
    encoder_resolution: float = 1e-6
    """Position resolution (m): the paper's 1 um encoder (the ISC3N has 50 nm)."""
    input_mode: str = 'analog'
    """Plant input mode: the paper drove the amplifier's analog input."""
    dc_settle: float = 0.3
    """Start-up time excluded from a constant-voltage run's velocity fit (s)."""
    dc_travel: float = 0.04
    """Nominal travel of a constant-voltage run (m): 40 mm of the 60 mm to an end stop."""
    dc_max_duration: float = 10.0
    """Longest constant-voltage run (s), for the smallest voltages."""
    lag_window: int = 100
    """Lag window size ``M`` of the ETFE (samples)."""
    frequency_points: int = 512
    """ETFE frequencies ``pi k / N`` rad/sample, k = 1..N."""

    def __post_init__(self) -> None:
        """Reject settings the experiment cannot run with; the message names the field."""
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name == 'input_mode':
                if value not in ('analog', 'digital'):
                    raise ValueError(f"input_mode must be 'analog' or 'digital', got {value!r}")
            elif field.type == 'int':
                if isinstance(value, bool) or not isinstance(value, int | np.integer):
                    raise ValueError(f'{field.name} must be an integer, got {value!r}')
            elif isinstance(value, bool) or not isinstance(value, int | float | np.number) \
                    or not math.isfinite(value):
                raise ValueError(f'{field.name} must be a finite number, got {value!r}')
        for name in ('sample_time', 'first_frequency', 'frequency_step', 'cycles', 'dac_range',
                     'encoder_resolution', 'dc_settle', 'dc_travel', 'lag_window',
                     'frequency_points'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive, got {getattr(self, name)!r}')
        if self.dac_bits < 0:
            raise ValueError(f'dac_bits must not be negative, got {self.dac_bits!r}')
        if self.last_frequency < self.first_frequency:
            raise ValueError(f'last_frequency ({self.last_frequency}) must not be below '
                             f'first_frequency ({self.first_frequency})')
        nyquist = 0.5 / self.sample_time
        if self.last_frequency > nyquist:
            raise ValueError(f'last_frequency ({self.last_frequency} Hz) must not exceed the '
                             f'Nyquist frequency of sample_time ({nyquist:g} Hz)')
        if self.dc_max_duration <= self.dc_settle + 10 * self.sample_time:
            raise ValueError(f'dc_max_duration ({self.dc_max_duration}) must exceed dc_settle '
                             f'({self.dc_settle}) by at least ten samples')

    @property
    def frequencies(self) -> np.ndarray:
        """Return the swept frequencies (Hz)."""
        count = int(math.floor((self.last_frequency - self.first_frequency)
                               / self.frequency_step + 1e-9)) + 1
        return self.first_frequency + self.frequency_step * np.arange(count)


@dataclass(frozen=True)
class OpenLoopRecord:
    """One open-loop run as the DAQ logged it, one row per tick (SI)."""

    time: np.ndarray
    """Tick times from the start (s)."""
    voltage: np.ndarray
    """DAQ output held during each tick (V)."""
    position: np.ndarray
    """Encoder position at each tick, before that tick's output acts (m)."""
    velocity: np.ndarray
    """Backward difference of ``position`` (m/s), 0 at the first tick (rest)."""


@dataclass(frozen=True)
class BodeSummary:
    """The figures appendix E reads off a Bode gain plot."""

    low_frequency_gain_db: float
    """Mean gain over :data:`LOW_FREQUENCY_BAND` (dB re 1 m/s/V)."""
    bandwidth: float
    """First frequency where the gain is 3 dB below the low-frequency gain (Hz; nan if none)."""
    peak_db: float
    """Largest gain above the low-frequency gain (dB)."""
    peak_frequency: float
    """Frequency of that largest gain (Hz)."""

    @property
    def underdamped(self) -> bool:
        """Whether the peak is a resonance (at least :data:`RESONANCE_THRESHOLD_DB`)."""
        return self.peak_db >= RESONANCE_THRESHOLD_DB


@dataclass(frozen=True)
class MagnitudeResult:
    """ETFE of one sweep magnitude beside appendix E Table 1's model for it."""

    rms_voltage: float
    """RMS magnitude of the swept sine (V)."""
    frequencies: np.ndarray
    """ETFE frequencies up to the last swept one (Hz)."""
    gain_db: np.ndarray
    """ETFE Bode gain (dB re 1 m/s/V)."""
    summary: BodeSummary
    """Figures of ``gain_db``."""
    table1_band: float | None
    """Key of the Table 1 model for this magnitude (0.35 = the 1.0-0.35 V band), or None."""
    table1_gain_db: np.ndarray | None
    """That model's Bode gain at ``frequencies`` (dB re 1 m/s/V)."""
    table1_summary: BodeSummary | None
    """Figures of ``table1_gain_db``."""


@dataclass(frozen=True)
class DcGainResult:
    """One constant-voltage run of the DC-gain test (appendix E Fig. 6)."""

    voltage: float
    """Constant input (V)."""
    velocity: float
    """Steady load velocity (m/s)."""
    duration: float
    """Run length (s)."""

    @property
    def gain(self) -> float:
        """Velocity over voltage (m/s/V)."""
        return self.velocity / self.voltage


def swept_sine(rms_voltage: float, settings: IdentificationSettings) -> np.ndarray:
    """Return the discretely swept sine of RMS ``rms_voltage`` (V), one value per tick.

    Frequency ``f_k`` lasts ``cycles / f_k`` s from ``t_k`` (the end of the previous one),
    ``u = sqrt(2) V sin(2 pi f_k (t - t_k))``, sampled at the ticks ``n T``.
    """
    if not (math.isfinite(rms_voltage) and rms_voltage > 0):
        raise ValueError(f'rms_voltage must be a positive number of volts, got {rms_voltage!r}')
    frequencies = settings.frequencies
    ends = np.cumsum(settings.cycles / frequencies)
    starts = ends - settings.cycles / frequencies
    time = np.arange(int(math.ceil(ends[-1] / settings.sample_time - 1e-9))) \
        * settings.sample_time
    index = np.searchsorted(ends, time, side='right')
    return math.sqrt(2.0) * rms_voltage * np.sin(
        2 * np.pi * frequencies[index] * (time - starts[index]))


def dac_output(voltage: np.ndarray, settings: IdentificationSettings) -> np.ndarray:
    """Return what the DAQ writes for ``voltage`` (V): clipped and rounded to its steps."""
    volts = np.clip(np.asarray(voltage, dtype=float), -settings.dac_range, settings.dac_range)
    if settings.dac_bits == 0:
        return volts
    step = 2 * settings.dac_range / 2 ** settings.dac_bits
    codes = np.clip(np.round(volts / step), -2 ** (settings.dac_bits - 1),
                    2 ** (settings.dac_bits - 1) - 1)
    return codes * step


def experiment_parameters(params: PlantParameters,
                          settings: IdentificationSettings) -> PlantParameters:
    """Return ``params`` as the experiment runs them: its input mode, encoder, mid-stroke."""
    return replace(params, input_mode=settings.input_mode,
                   encoder_resolution=settings.encoder_resolution,
                   initial_position=params.stroke / 2)


def run_open_loop(params: PlantParameters, voltage: np.ndarray,
                  settings: IdentificationSettings, seed: int = 0) -> OpenLoopRecord:
    """Drive the plant from rest at mid-stroke with ``voltage`` (V per tick); log it.

    Raises ``RuntimeError`` if the load reaches an end stop (the run is then no open-loop
    response).
    """
    plant = Plant(experiment_parameters(params, settings), seed=seed)
    written = dac_output(voltage, settings)
    first = plant.encoder_count()
    counts, truth = plant.advance_many(settings.sample_time, written * RPM_PER_VOLT)
    if truth.size and (truth.min() <= 0.0 or truth.max() >= params.stroke):
        raise RuntimeError(f'the load reached an end stop (travel {truth.min() * 1e3:.1f} to '
                           f'{truth.max() * 1e3:.1f} mm of {params.stroke * 1e3:g} mm); '
                           'shorten the run or lower the voltage')
    logged = np.concatenate(([first], counts[:-1]))
    position = ((logged - params.encoder_preset) % ENCODER_MODULUS) * settings.encoder_resolution
    velocity = np.diff(position, prepend=position[:1]) / settings.sample_time
    time = np.arange(written.size) * settings.sample_time
    return OpenLoopRecord(time=time, voltage=written, position=position, velocity=velocity)


def etfe(u: np.ndarray, y: np.ndarray, sample_time: float, lag_window: int = 100,
         points: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Return frequencies (Hz) and the lag-window smoothed ETFE ``Phi_yu / Phi_u``.

    Frequencies ``k / (2 points T)``, k = 1..points; the method: docs/campaign.md.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.ndim != 1 or u.shape != y.shape:
        raise ValueError(f'u and y must be one-dimensional of equal length, got {u.shape} '
                         f'and {y.shape}')
    if not 0 < lag_window < u.size:
        raise ValueError(f'lag_window must lie in (0, samples {u.size}), got {lag_window!r}')
    if points < 1:
        raise ValueError(f'points must be positive, got {points!r}')
    u = u - u.mean()
    y = y - y.mean()
    n = u.size
    lags = np.arange(-lag_window, lag_window + 1)
    window = scipy.signal.get_window('hann', 2 * lag_window + 1, fftbins=False)
    # An FFT over a multiple of 2 points that holds every lag; keep the bins pi k / points.
    stride = -(-(2 * lag_window + 1) // (2 * points))
    length = 2 * points * stride
    spectra = []
    for signal in (y, u):
        covariance = scipy.signal.correlate(signal, u, mode='full', method='fft')[n - 1 + lags]
        circular = np.zeros(length)
        circular[lags % length] = window * covariance / n
        spectra.append(np.fft.fft(circular)[stride:stride * (points + 1):stride])
    frequencies = np.arange(1, points + 1) / (2 * points * sample_time)
    return frequencies, spectra[0] / spectra[1]


def bode_summary(frequencies: np.ndarray, gain_db: np.ndarray) -> BodeSummary:
    """Return low-frequency gain, -3 dB bandwidth and peak of a Bode gain curve."""
    low_band = (frequencies >= LOW_FREQUENCY_BAND[0] - 1e-9) \
        & (frequencies <= LOW_FREQUENCY_BAND[1] + 1e-9)
    if not low_band.any():
        raise ValueError(f'frequencies must include the low-frequency band '
                         f'{LOW_FREQUENCY_BAND} Hz')
    low = float(np.mean(gain_db[low_band]))
    above = np.flatnonzero((frequencies > LOW_FREQUENCY_BAND[1]) & (gain_db < low - 3.0))
    bandwidth = math.nan
    if above.size:
        i = int(above[0])
        f0, f1, g0, g1 = frequencies[i - 1], frequencies[i], gain_db[i - 1], gain_db[i]
        bandwidth = float(f0 + (f1 - f0) * (g0 - (low - 3.0)) / (g0 - g1))
    peak = int(np.argmax(gain_db))
    return BodeSummary(low_frequency_gain_db=low, bandwidth=bandwidth,
                       peak_db=float(gain_db[peak] - low),
                       peak_frequency=float(frequencies[peak]))


def table1_band(rms_voltage: float) -> float | None:
    """Return the Table 1 key for ``rms_voltage``: the highest band at or below it."""
    keys = [k for k in identified_velocity_models() if k <= rms_voltage + 1e-9]
    return max(keys) if keys else None


def model_gain_db(model: ct.TransferFunction, frequencies: np.ndarray) -> np.ndarray:
    """Return the Bode gain of ``model`` at ``frequencies`` (Hz) in dB (python-control)."""
    response = ct.frequency_response(model, 2 * np.pi * np.asarray(frequencies))
    return 20 * np.log10(np.asarray(response.magnitude).ravel())


def identify_magnitude(params: PlantParameters, rms_voltage: float,
                       settings: IdentificationSettings, seed: int = 0) -> MagnitudeResult:
    """Run the swept sine of ``rms_voltage`` (V RMS) and estimate its ETFE gain."""
    record = run_open_loop(params, swept_sine(rms_voltage, settings), settings, seed)
    frequencies, response = etfe(record.voltage, record.velocity, settings.sample_time,
                                 settings.lag_window, settings.frequency_points)
    keep = frequencies <= settings.last_frequency + 1e-9
    frequencies = frequencies[keep]
    gain_db = 20 * np.log10(np.abs(response[keep]))
    band = table1_band(rms_voltage)
    model_db = None if band is None else model_gain_db(identified_velocity_models()[band],
                                                       frequencies)
    return MagnitudeResult(
        rms_voltage=rms_voltage, frequencies=frequencies, gain_db=gain_db,
        summary=bode_summary(frequencies, gain_db), table1_band=band, table1_gain_db=model_db,
        table1_summary=None if model_db is None else bode_summary(frequencies, model_db))


def dc_gain(params: PlantParameters, voltage: float, settings: IdentificationSettings,
            seed: int = 0) -> DcGainResult:
    """Hold ``voltage`` (V) from rest at mid-stroke; return the steady velocity over it.

    The voltage is what the DAQ writes for ``voltage`` (its nearest step). The run lasts
    ``dc_settle`` plus the time for ``dc_travel`` at the nominal gain ``Dp kappa_v / A``, at
    most ``dc_max_duration``.
    """
    written = float(dac_output(np.array([voltage]), settings)[0]) \
        if math.isfinite(voltage) else 0.0
    if written == 0.0:
        raise ValueError(f'voltage must be finite and at least half a DAQ step from 0 V, '
                         f'got {voltage!r}')
    nominal = params.pump_displacement * params.motor_gain / params.area
    duration = min(settings.dc_settle + settings.dc_travel / (nominal * abs(written)),
                   settings.dc_max_duration)
    ticks = int(round(duration / settings.sample_time))
    record = run_open_loop(params, np.full(ticks, voltage), settings, seed)
    steady = record.time >= settings.dc_settle
    slope = np.polyfit(record.time[steady], record.position[steady], 1)[0]
    return DcGainResult(voltage=written, velocity=float(slope),
                        duration=ticks * settings.sample_time)


def paper_statement(rms_voltage: float) -> str:
    """Return what appendix E sections 6 and 9 say about the Bode gain at ``rms_voltage``."""
    if rms_voltage >= UNDERDAMPED_BAND - 1e-9:
        return f'{PAPER_GAIN_DB:g} dB, ~{PAPER_BANDWIDTH:g} Hz, underdamped'
    if abs(rms_voltage - 0.1) < 1e-9:
        return f'{PAPER_LOW_GAIN_DB:g} dB, ~{PAPER_LOW_BANDWIDTH:g} Hz, overdamped'
    return 'overdamped, bandwidth falling towards 0.1 V'


def _cell(summary: BodeSummary | None) -> tuple[str, str, str]:
    if summary is None:
        return '-', '-', '-'
    kind = 'under' if summary.underdamped else 'over'
    return (f'{summary.low_frequency_gain_db:.1f}', f'{summary.bandwidth:.1f}',
            f'{summary.peak_db:+.1f} @ {summary.peak_frequency:.0f} ({kind})')


def summary_markdown(results: Sequence[MagnitudeResult], dc_results: Sequence[DcGainResult],
                     settings: IdentificationSettings, source: str) -> str:
    """Return the Markdown report: Bode figures per magnitude and the DC gain per voltage."""
    lines = [
        '# Appendix E identification on the simulated plant', '',
        f'Plant: `{source}`, input mode `{settings.input_mode}`, encoder '
        f'{settings.encoder_resolution * 1e6:g} um, DAQ '
        + (f'{settings.dac_bits} bit over +-{settings.dac_range:g} V' if settings.dac_bits
           else 'exact') + f', tick {settings.sample_time * 1e3:g} ms. Swept sine '
        f'{settings.first_frequency:g}-{settings.last_frequency:g} Hz in '
        f'{settings.frequency_step:g} Hz steps, {settings.cycles} cycles each; ETFE with lag '
        f'window {settings.lag_window} at {settings.frequency_points} points. Gains in dB re '
        f'1 m/s/V; low-frequency gain = mean over {LOW_FREQUENCY_BAND[0]:g}-'
        f'{LOW_FREQUENCY_BAND[1]:g} Hz; peak in dB above it @ Hz, underdamped when '
        f'>= {RESONANCE_THRESHOLD_DB:g} dB.', '',
        '| V RMS | gain (dB) | Table 1 gain (dB) | bandwidth (Hz) | Table 1 bandwidth (Hz) '
        '| peak | Table 1 peak | Table 1 model | paper |',
        '|---|---|---|---|---|---|---|---|---|',
    ]
    for result in results:
        ours, model = _cell(result.summary), _cell(result.table1_summary)
        band = '-' if result.table1_band is None else (
            '1.0-0.35 V' if result.table1_band == UNDERDAMPED_BAND
            else f'{result.table1_band:.2f} V')
        lines.append(f'| {result.rms_voltage:.2f} | {ours[0]} | {model[0]} | {ours[1]} | '
                     f'{model[1]} | {ours[2]} | {model[2]} | {band} | '
                     f'{paper_statement(result.rms_voltage)} |')
    if dc_results:
        lines += ['', f'DC gain (constant voltage from rest at mid-stroke; paper Fig. 6: '
                      f'{PAPER_DC_GAIN} m/s/V over most of the range, changing near 0 V):', '',
                  '| voltage (V) | velocity (mm/s) | gain (m/s/V) | gain / 0.0136 | run (s) |',
                  '|---|---|---|---|---|']
        for dc in dc_results:
            lines.append(f'| {dc.voltage:+.3f} | {dc.velocity * 1e3:+.4f} | {dc.gain:.5f} | '
                         f'{dc.gain / PAPER_DC_GAIN:.3f} | {dc.duration:.2f} |')
    return '\n'.join(lines) + '\n'


def plot_bode(results: Sequence[MagnitudeResult], path: Path) -> None:
    """Write our ETFE gains (as Fig. 10) beside Table 1's model gains (Fig. 11) to ``path``."""
    import matplotlib.pyplot as plt

    fig, (ours, table) = plt.subplots(1, 2, figsize=(13, 5.5), sharey=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(results), 1)))
    for result, colour in zip(results, colours, strict=False):
        ours.semilogx(result.frequencies, result.gain_db, color=colour, lw=1,
                      label=f'{result.rms_voltage:.2f} V')
    last = max(r.frequencies[-1] for r in results)
    hertz = np.geomspace(1.0, last, 600)
    for key, model in identified_velocity_models().items():
        label = '1.0-0.35 V' if key == UNDERDAMPED_BAND else f'{key:.2f} V'
        table.semilogx(hertz, model_gain_db(model, hertz), lw=1.2, label=label)
    ours.set_title('Simulated plant: ETFE gain per RMS input (as appendix E Fig. 10)')
    table.set_title('Appendix E Table 1 models (Fig. 11)')
    for ax in (ours, table):
        ax.axhline(PAPER_GAIN_DB, color='k', lw=0.6, ls='--')
        ax.axhline(PAPER_LOW_GAIN_DB, color='k', lw=0.6, ls=':')
        ax.set_xlabel('frequency (Hz)')
        ax.set_xlim(1.0, last)
        ax.set_ylim(-110.0, -20.0)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    ours.set_ylabel('|Xdot / U| (dB re 1 m/s/V)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_dc_gain(dc_results: Sequence[DcGainResult], path: Path) -> None:
    """Write the DC gain against the constant input voltage (as appendix E Fig. 6)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for sign, label in ((-1.0, None), (1.0, 'simulated plant')):
        branch = sorted((dc for dc in dc_results if dc.voltage * sign > 0),
                        key=lambda dc: dc.voltage)
        ax.plot([dc.voltage for dc in branch], [dc.gain for dc in branch], 'o-', ms=3,
                color='C0', label=label)
    ax.axhline(PAPER_DC_GAIN, color='k', ls='--', lw=0.8, label=f'paper {PAPER_DC_GAIN} m/s/V')
    ax.set_xscale('symlog', linthresh=0.01)
    ax.set_xlabel('constant input voltage (V)')
    ax.set_ylabel('velocity / voltage (m/s/V)')
    ax.set_title('Open-loop DC gain (as appendix E Fig. 6)')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
