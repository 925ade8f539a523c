"""``identify``: appendix E's open-loop identification run on the simulated plant, with plots."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from eha_sim.campaign import arguments
from eha_sim.campaign.identification import (
    DC_VOLTAGES,
    MAGNITUDES,
    QUICK_DC_VOLTAGES,
    QUICK_LAST_FREQUENCY,
    QUICK_MAGNITUDES,
    IdentificationSettings,
    dac_output,
    dc_gain,
    identify_magnitude,
    plot_bode,
    plot_dc_gain,
    summary_markdown,
)
from eha_sim.plant.model import (
    CALIBRATED_CONFIG,
    DEFAULT_CONFIG,
    PlantParameters,
    default_parameters,
)


def main(argv: list[str] | None = None) -> int:
    """Run appendix E's identification on the plant; print and write the report and plots."""
    parser = argparse.ArgumentParser(
        prog='identify', description="Appendix E's open-loop identification on the plant.")
    parser.add_argument('--out', type=Path, default=Path(), help='output directory')
    parser.add_argument('--plant-config', type=Path, default=None,
                        help='plant parameters YAML (default: the calibrated plant)')
    parser.add_argument('--voltages', type=float, nargs='+', default=None,
                        help='sweep RMS magnitudes (V); default 0.10..1.00 in 0.05 V steps')
    parser.add_argument('--dc-voltages', type=float, nargs='+', default=None,
                        help='constant voltages of the DC-gain test (V)')
    parser.add_argument('--input-mode', choices=('analog', 'digital'), default='analog',
                        help="plant input (default 'analog', as the paper)")
    parser.add_argument('--encoder-resolution', type=float, default=1e-6,
                        help='encoder resolution (m); default 1e-6, the paper\'s encoder')
    parser.add_argument('--dac-bits', type=int, default=12,
                        help='DAQ resolution (bits, 0 = exact); default 12')
    parser.add_argument('--seed', type=arguments.seed, default=0, help='first plant seed')
    parser.add_argument('--quick', action='store_true',
                        help=f'{len(QUICK_MAGNITUDES)} magnitudes, 1-'
                             f'{QUICK_LAST_FREQUENCY:g} Hz, fewer DC voltages (tests, CI)')
    args = parser.parse_args(argv)
    try:
        settings = IdentificationSettings(
            input_mode=args.input_mode, encoder_resolution=args.encoder_resolution,
            dac_bits=args.dac_bits)
        if args.quick:
            settings = replace(settings, last_frequency=QUICK_LAST_FREQUENCY)
        params = default_parameters() if args.plant_config is None \
            else PlantParameters.from_yaml(args.plant_config)
        for v in args.voltages or ():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'--voltages must be positive RMS volts, got {v!r}')
        for v in args.dc_voltages or ():
            if dac_output(np.array([v]), settings)[0] == 0 or not math.isfinite(v):
                raise ValueError(f'--dc-voltages must be finite and at least half a DAQ '
                                 f'step from 0 V, got {v!r}')
    except (OSError, ValueError) as error:
        print(f'identify: {error}', file=sys.stderr)
        return 2
    magnitudes = args.voltages or (QUICK_MAGNITUDES if args.quick else MAGNITUDES)
    dc_voltages = args.dc_voltages or (QUICK_DC_VOLTAGES if args.quick else DC_VOLTAGES)
    source = str(args.plant_config or (CALIBRATED_CONFIG if CALIBRATED_CONFIG.exists()
                                       else DEFAULT_CONFIG))

    import matplotlib

    matplotlib.use('Agg')

    try:
        results = []
        for i, rms in enumerate(magnitudes):
            results.append(identify_magnitude(params, rms, settings, seed=args.seed + i))
            print(f'  swept sine {rms:.2f} V RMS done', flush=True)
        dc_results = [dc_gain(params, v, settings, seed=args.seed + i)
                      for i, v in enumerate(dc_voltages)]
    except RuntimeError as error:
        print(f'identify: {error}', file=sys.stderr)
        return 1
    report = summary_markdown(results, dc_results, settings, source)
    print(report)
    args.out.mkdir(parents=True, exist_ok=True)
    paths = (args.out / 'identification.md', args.out / 'identification_bode.png',
             args.out / 'identification_dc_gain.png')
    paths[0].write_text(report, encoding='utf-8')
    plot_bode(results, paths[1])
    plot_dc_gain(dc_results, paths[2])
    print('wrote ' + ', '.join(str(p) for p in paths))
    return 0


if __name__ == '__main__':
    sys.exit(main())
