"""Fit the set parameters of the EHA fuzzy controller and write eha_fuzzy.fis and .yaml.

The thesis (sections 5.7 and 5.8) fixes the structure but not the set parameters; see
README.md in this directory for the targets, the method and the result. Run from the
repository root:

    PYTHONPATH=src/eha_controller python src/eha_controller/config/fit_eha_fuzzy.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.optimize import NonlinearConstraint, brentq, differential_evolution

from eha_controller.fis import save_system
from eha_controller.fuzzy import (
    InputVariable,
    MembershipFunction,
    OutputFunction,
    OutputVariable,
    Rule,
    SugenoSystem,
    Term,
)

STROKE = 0.12
LARGE_SHOULDER = 1e-3
GAINS = {'low': 585.0, 'average': 750.0, 'high': 1000.0, 'veryhigh': 1250.0}
UM = 1e-6
# Free parameters (metres): sigma_large, sigma_medium, c_medium, sigma_small, c_small,
# sigma_verysmall. Differential evolution searches each bound interval normalised to [0, 1].
BOUNDS = [(10 * UM, 1000 * UM), (10 * UM, 500 * UM), (100 * UM, 1000 * UM), (5 * UM, 200 * UM),
          (20 * UM, 300 * UM), (5 * UM, 200 * UM)]
GRID = np.concatenate([np.linspace(0.0, 1.2e-3, 4801), np.geomspace(1.2005e-3, STROKE, 200)])
SIGNIFICANT_DIGITS = 6


def build(params: np.ndarray) -> SugenoSystem:
    """Return the EHA system for the free parameters."""
    s_l, s_m, c_m, s_s, c_s, s_v = (float(v) for v in params)
    error = InputVariable('error', (0.0, STROKE), (
        MembershipFunction('large', 'gauss2mf', (s_l, LARGE_SHOULDER, STROKE, STROKE)),
        MembershipFunction('medium', 'gaussmf', (s_m, c_m)),
        MembershipFunction('small', 'gaussmf', (s_s, c_s)),
        MembershipFunction('verysmall', 'gaussmf', (s_v, 0.0)),
    ))
    gain = OutputVariable('Kp', (GAINS['low'], GAINS['veryhigh']), tuple(
        OutputFunction(name, 'constant', (value,)) for name, value in GAINS.items()
    ))
    # large -> low, medium -> average, small -> high, verysmall -> veryhigh
    rules = tuple(Rule((Term(0, i),), (i,)) for i in range(4))
    return SugenoSystem('eha_fuzzy', (error,), (gain,), rules, 'min', 'max', 'wtaver')


def crossover(system: SugenoSystem, a: int, b: int) -> tuple[float, float]:
    """Return (position, membership) where adjacent sets ``a`` (inner) and ``b`` cross."""
    mf_a, mf_b = system.inputs[0].mfs[a], system.inputs[0].mfs[b]
    c_a, c_b = mf_a.params[1], mf_b.params[1]  # gaussmf centre c, gauss2mf left centre c1

    def difference(x: float) -> float:
        return float(mf_a(x) - mf_b(x))

    x = brentq(difference, c_a, c_b, xtol=1e-12)
    return x, float(mf_a(x))


def levels(system: SugenoSystem) -> np.ndarray:
    """Crossover memberships verysmall/small, small/medium, medium/large."""
    return np.array([crossover(system, i, i - 1)[1] for i in (3, 2, 1)])


def log_slope(mf: MembershipFunction, x: np.ndarray) -> np.ndarray:
    """Return d ln(mu)/dx of a gaussmf or gauss2mf set."""
    if mf.kind == 'gaussmf':
        sigma, c = mf.params
        return (c - x) / sigma**2
    s1, c1, s2, c2 = mf.params
    return np.where(x < c1, (c1 - x) / s1**2, 0.0) + np.where(x > c2, (c2 - x) / s2**2, 0.0)


def rising_share(system: SugenoSystem) -> float:
    """Largest share of rising terms in dKp/dx over the grid (0: every term falls).

    With normalised firing strengths p_i, rule gains z_i and l_i = d ln(mu_i)/dx,
    dKp/dx = sum_{i<j} p_i p_j (z_i - z_j) (l_i - l_j). Where the returned share is below
    1/2, Kp strictly falls; the fit demands at most 1/3, so the falling terms outweigh the
    rising ones at least twice at every grid point.
    """
    mfs = system.inputs[0].mfs
    w = np.array([mf(GRID) for mf in mfs])
    p = w / w.sum(axis=0)
    slopes = np.array([log_slope(mf, GRID) for mf in mfs])
    z = [system.outputs[0].mfs[rule.consequent[0]].params[0] for rule in system.rules]
    rising = np.zeros_like(GRID)
    total = np.zeros_like(GRID)
    for i in range(len(mfs)):
        for j in range(i + 1, len(mfs)):
            term = p[i] * p[j] * (z[i] - z[j]) * (slopes[i] - slopes[j])
            rising += np.maximum(term, 0.0)
            total += np.abs(term)
    share = np.divide(rising, total, out=np.zeros_like(total), where=total > 0)
    return float(share.max())


def figures(system: SugenoSystem) -> dict[str, float]:
    """Return the target quantities of a candidate system."""
    kp = system.scalar()
    curve = system.evaluate_array([GRID])
    return {
        'kp_0': kp(0.0),
        'kp_57_4um': kp(57.4 * UM),
        'kp_1mm': kp(LARGE_SHOULDER),
        'kp_stroke': kp(STROKE),
        'small_medium_crossover': crossover(system, 2, 1)[0],
        'max_rise': float(np.max(np.diff(curve))),
        'rising_share': rising_share(system),
    }


def constraints(params: np.ndarray) -> np.ndarray:
    """Constraint vector: Kp(0), Kp(1 mm), Kp(57.4 um), crossover, monotonicity."""
    f = figures(build(params))
    return np.array([
        f['kp_0'], f['kp_1mm'], f['kp_57_4um'], f['small_medium_crossover'] / UM,
        f['rising_share'],
    ])


# Design constraints of the search, and the looser acceptance limits (the targets) that the
# rounded result must meet: Kp(0) within 1 of 1250, Kp(1 mm) within 5 of 585, Kp(57.4 um)
# within 10 of 1060, crossover near 150 um, Kp strictly falling (rising share below 1/2).
LOWER = [1249.5, -np.inf, 1059.5, 149.5, -np.inf]
UPPER = [np.inf, 587.5, 1060.5, 150.5, 1 / 3]
ACCEPT_LOWER = [1249.0, -np.inf, 1050.0, 145.0, -np.inf]
ACCEPT_UPPER = [np.inf, 590.0, 1070.0, 155.0, 0.5]


def objective(params: np.ndarray) -> float:
    """Negative log of the smallest crossover membership (maximise the weakest overlap)."""
    return -float(np.log(np.min(levels(build(params)))))


def round_significant(values: np.ndarray, digits: int) -> np.ndarray:
    """Round to ``digits`` significant digits."""
    return np.array([float(f'{v:.{digits - 1}e}') for v in values])


def main() -> int:
    """Run the fit, print the result and write eha_fuzzy.fis and eha_fuzzy.yaml."""
    result = differential_evolution(
        objective, BOUNDS, constraints=(NonlinearConstraint(constraints, LOWER, UPPER),),
        seed=1, popsize=15, maxiter=4000, tol=1e-9, polish=False,
    )
    params = round_significant(result.x, SIGNIFICANT_DIGITS)
    check = constraints(params)
    if not np.all((check >= ACCEPT_LOWER) & (check <= ACCEPT_UPPER)):
        print(f'rounded parameters violate the targets: {check}', file=sys.stderr)
        return 1
    system = build(params)
    here = Path(__file__).resolve().parent
    save_system(system, here / 'eha_fuzzy.fis')
    save_system(system, here / 'eha_fuzzy.yaml')
    print(f'differential evolution: {result.message} ({result.nfev} evaluations)')
    for mf in system.inputs[0].mfs:
        print(f'{mf.name:10s} {mf.kind:9s} {list(mf.params)}')
    print('crossover levels (vs/s, s/m, m/l):', np.round(levels(system), 4))
    for key, value in figures(system).items():
        print(f'{key:24s} {value:.6g}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
