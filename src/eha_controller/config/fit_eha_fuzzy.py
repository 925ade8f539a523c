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
SETS = ('large', 'medium', 'small', 'verysmall')
RULES = dict(zip(SETS, GAINS, strict=True))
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
    rules = tuple(Rule((Term(0, i),), (list(GAINS).index(RULES[s]),))
                  for i, s in enumerate(SETS))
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
    }


def constraints(params: np.ndarray) -> np.ndarray:
    """Constraint vector: Kp(0), Kp(1 mm), Kp(57.4 um), crossover, monotonicity."""
    f = figures(build(params))
    return np.array([
        f['kp_0'], f['kp_1mm'], f['kp_57_4um'], f['small_medium_crossover'] / UM, f['max_rise'],
    ])


LOWER = [1249.5, -np.inf, 1059.5, 149.5, -np.inf]
UPPER = [np.inf, 587.5, 1060.5, 150.5, 1e-9]  # rise: rounding noise only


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
    if not np.all((check >= LOWER) & (check <= UPPER)):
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
