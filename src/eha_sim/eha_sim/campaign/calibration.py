"""The plant's calibration: its free parameters, the cost of a candidate, the search's start.

The cost scores a candidate's thesis-table cells and orderings as the fidelity goal judges
them, plus appendix E's identified gains and bandwidths, and optionally the thesis text's
claims about the fuzzy controller (docs/campaign.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from eha_sim.campaign.fidelity import (
    GOAL_ABSOLUTE_NM,
    ClaimCheck,
    FidelityCell,
    OrderingCheck,
    absolute_goal_distance_nm,
    claim_checks,
)
from eha_sim.campaign.identification import BodeSummary, IdentificationSettings, identify_magnitude
from eha_sim.campaign.measurement import RunMetrics
from eha_sim.campaign.results import results_document
from eha_sim.plant.model import PlantParameters

MISSING_COST = 4.0
"""Cost of a cell with no value (no run measured it), and the most any cell costs: a factor of
e^2 = 7.4 off, so that one cell near zero cannot outweigh the rest of the tables."""


@dataclass(frozen=True)
class FreeParameter:
    """A plant parameter the fit may move, with its bounds (searched in log space)."""

    name: str
    low: float
    high: float


FREE_PARAMETERS = (
    FreeParameter('static_friction', 1.0, 60.0),
    FreeParameter('coulomb_friction', 0.3, 40.0),
    FreeParameter('stribeck_velocity', 1e-5, 1e-2),
    FreeParameter('friction_memory_time', 0.02, 20.0),
    FreeParameter('reversal_contact_state', 0.01, 1.0),
    FreeParameter('initial_contact_state', 0.05, 1.0),
    FreeParameter('presliding_stiffness', 1e7, 1e10),
    FreeParameter('slip_weakening_force', 0.01, 10.0),
    FreeParameter('slip_weakening_distance', 1e-8, 1e-4),
    FreeParameter('cross_port_leakage', 5e-14, 1e-12),
    FreeParameter('motor_deadband', 1e-5, 5e-3),
    FreeParameter('motor_low_speed_voltage', 1e-5, 5e-3),
    FreeParameter('motor_static_friction', 1e-5, 0.3),
    FreeParameter('motor_coulomb_friction', 1e-5, 0.3),
    FreeParameter('motor_pressure_breakaway', 1e-9, 5e-6),
    FreeParameter('static_friction_spread_run', 0.01, 0.5),
    FreeParameter('static_friction_spread_event', 1e-3, 0.3),
    FreeParameter('initial_pressure', 0.5e6, 3e6),
    FreeParameter('tooth_dip_compliance', 2e-16, 2e-14),
    FreeParameter('pump_rest_slip', 1e-14, 2e-12),
    FreeParameter('pump_lift_speed', 0.01, 5.0),
    FreeParameter('velocity_strengthening_force', 0.1, 100.0),
    FreeParameter('velocity_strengthening_speed', 1e-8, 1e-4),
    FreeParameter('turbulent_slip_fraction', 0.05, 1.0),
    FreeParameter('turbulent_slip_transition', 1e3, 1e5),
)
"""Parameters the fit may move; the motor friction's range reaches appendix E's 0.1 V slowdown.

``initial_pressure`` is the mean chamber pressure a test starts from (a guess in
``plant.yaml``): above the make-up level the unequal chambers' drain leakage decays at
unequal rates, which drifts ``p1 - p2`` by 8-10 kPa/s from 2 MPa at 1-2 cm, half of what one
speed word of pump flow builds, so it bears on where a slow approach stops."""

OPT_IN_PARAMETERS = ('pump_rest_slip', 'pump_lift_speed', 'velocity_strengthening_force',
                     'velocity_strengthening_speed', 'turbulent_slip_fraction',
                     'turbulent_slip_transition')
"""Free parameters of mechanisms that are off unless named (``calibrate --free``)."""


def free_parameters(names: Sequence[str] | None = None) -> tuple[FreeParameter, ...]:
    """Return the named free parameters (default: all but :data:`OPT_IN_PARAMETERS`).

    Raises:
        ValueError: A name is not a free parameter.

    """
    known = {p.name: p for p in FREE_PARAMETERS}
    if names is None:
        return tuple(p for p in FREE_PARAMETERS if p.name not in OPT_IN_PARAMETERS)
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        msg = (f'unknown free parameter(s) {", ".join(unknown)}' if unknown else
               'no free parameter named') + f' (known: {", ".join(known)})'
        raise ValueError(msg)
    return tuple(known[n] for n in dict.fromkeys(names))


IDENTIFICATION_TARGETS = ((0.1, -40.0, 8.0), (0.35, -37.0, 55.0), (1.0, -37.0, 55.0))
"""Appendix E sections 6 and 9: (RMS input V, Bode gain dB, bandwidth Hz) of the fit."""
IDENTIFICATION_LAST_FREQUENCY = 200.0
"""Last swept frequency (Hz) of the fit's sweeps: past every bandwidth, 40 % of the time."""
GAIN_TOLERANCE_DB = 3.0
"""Gain error (dB) that costs 1 in the identification term."""
DE_MEMBERS_PER_PARAMETER = 4
"""Differential evolution's population per free parameter (the rows of its ``init``)."""


def cell_cost(ours: float, thesis: float, metric: str) -> float:
    """Score one cell (0 when equal, at most :data:`MISSING_COST`; see docs/campaign.md).

    ``metric`` and the units are the report's: ``error_nm``, ``error_um``, ``settle_s``,
    ``overshoot_pct``.
    """
    if not math.isfinite(ours):
        return MISSING_COST  # no run measured it
    return min(_cell_cost(ours, thesis, metric), MISSING_COST)


def _cell_cost(ours: float, thesis: float, metric: str) -> float:
    if metric == 'overshoot_pct':
        if math.copysign(1, ours) != math.copysign(1, thesis):
            return 2.0 + math.log(1 + abs(ours - thesis) / abs(thesis)) ** 2
        ours, thesis = abs(ours), abs(thesis)
    ratio_cost = math.log(max(ours / thesis, 1e-12)) ** 2
    off_nm = absolute_goal_distance_nm(metric, thesis, ours)
    if off_nm is not None:
        return min(ratio_cost, (off_nm / GOAL_ABSOLUTE_NM) ** 2)
    return ratio_cost


def table_cost(cells: Sequence[FidelityCell], orderings: Sequence[OrderingCheck]) -> float:
    """Sum of the cell costs plus one per ordering the report finds not kept."""
    return sum(cell_cost(c.ours, c.thesis, c.metric) for c in cells) + \
        sum(not o.kept for o in orderings)


def claims_cost(runs: Sequence[RunMetrics], thesis: Mapping[str, Any]
                ) -> tuple[float, list[ClaimCheck]]:
    """One per text claim about the fuzzy controller not kept, and the checks.

    ``runs`` are the PC/SGC table runs and the fuzzy runs of ``fidelity.claim_jobs``.
    """
    checks = claim_checks(results_document(runs, thesis))
    return float(sum(not c.kept for c in checks)), checks


def identification_cost(params: PlantParameters) -> tuple[float, dict[float, BodeSummary]]:
    """Appendix E term of the cost and the Bode figures per :data:`IDENTIFICATION_TARGETS`."""
    settings = replace(IdentificationSettings(), last_frequency=IDENTIFICATION_LAST_FREQUENCY)
    cost, summaries = 0.0, {}
    for rms, gain_db, bandwidth in IDENTIFICATION_TARGETS:
        summary = identify_magnitude(params, rms, settings).summary
        summaries[rms] = summary
        cost += ((summary.low_frequency_gain_db - gain_db) / GAIN_TOLERANCE_DB) ** 2
        cost += math.log(summary.bandwidth / bandwidth) ** 2 if math.isfinite(
            summary.bandwidth) else MISSING_COST
    return cost, summaries


def with_free_parameters(params: PlantParameters, x: np.ndarray,
                         free: Sequence[FreeParameter] | None = None) -> PlantParameters:
    """Return ``params`` with the ``free`` parameters at ``exp(x)``, clipped to their bounds.

    ``free`` defaults to :func:`free_parameters`. A sliding friction never exceeds its breakaway.
    """
    values = {}
    for p, v in zip(free_parameters() if free is None else free, x, strict=True):
        values[p.name] = float(np.clip(math.exp(v), p.low, p.high))
    for sliding, breakaway in (('coulomb_friction', 'static_friction'),
                               ('motor_coulomb_friction', 'motor_static_friction')):
        values[sliding] = min(values.get(sliding, getattr(params, sliding)),
                              values.get(breakaway, getattr(params, breakaway)))
    return replace(params, **values)


def write_best(out: Path, best: dict, seeds: int, evaluation: int,
               claims_weight: float = 0.0) -> None:
    """Write the best point so far (full precision) with its cost, so a stopped run keeps it."""
    claims = (f' and the text\'s claims about the fuzzy controller\n# ({claims_weight:g} per '
              'claim not kept, in the tables term)' if claims_weight > 0 else '')
    header = (f'# Plant parameters fitted by `calibrate` ({seeds} seeds, best at evaluation '
              f'{evaluation}) on the\n# proportional and switched-gain rows of '
              f'thesis Tables 6.1-6.14 and appendix E\'s swept sines{claims}; cost '
              f'{best["cost"]:.3f}\n# ({best["tables"]:.3f} tables + {best["identified"]:.3f} '
              'appendix E). See config/README.md for the\n# fitted parameters. The fuzzy '
              'results were not used. Regenerate: ros2 run eha_sim calibrate\n')
    out.write_text(header + best['params'].to_yaml())


def initial_population(x0: np.ndarray, bounds: list[tuple[float, float]], fraction: float,
                       members: int) -> np.ndarray:
    """Differential evolution's start: x0 and normal scatter of ``fraction`` of each range."""
    low, high = np.array(bounds).T
    rng = np.random.default_rng(0)
    scatter = x0 + fraction * (high - low) * rng.standard_normal((members - 1, len(x0)))
    return np.clip(np.vstack([x0, scatter]), low, high)


def initial_simplex(x0: np.ndarray, bounds: list[tuple[float, float]],
                    fraction: float) -> np.ndarray:
    """Nelder-Mead start: x0 and one vertex per parameter ``fraction`` of its range away."""
    simplex = [x0]
    for i, (low, high) in enumerate(bounds):
        vertex = x0.copy()
        step = fraction * (high - low)
        vertex[i] = x0[i] + step if x0[i] + step <= high else x0[i] - step
        simplex.append(vertex)
    return np.array(simplex)
