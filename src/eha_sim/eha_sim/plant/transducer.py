"""The differential pressure transducer a load-compensating controller needs.

Not on the thesis's rig: a 0-350 bar transducer across the chambers, read once per control
tick. It reports ``p1 - p2`` with Gaussian noise of ``pressure_noise`` [Pa RMS], quantised to
``pressure_resolution`` [Pa] (a 16-bit converter over 350 bar: 534 Pa). Its noise comes from
its own random stream, derived from the run's seed, so adding it changes no other signal.
"""

from __future__ import annotations

import numpy as np

from eha_sim.plant.model import PlantParameters

STREAM = 0x70726573
"""Spawn key of the transducer's random stream beside the plant's seed ('pres')."""


class PressureTransducer:
    """Measures the chamber pressure difference: noise, then quantisation."""

    def __init__(self, params: PlantParameters, seed: int) -> None:
        self.noise = params.pressure_noise
        self.resolution = params.pressure_resolution
        self._rng = np.random.default_rng([seed, STREAM])

    def measure_one(self, pressure_difference: float) -> float:
        """Return the reading [Pa] of one true ``p1 - p2`` [Pa] (the node's 1 kHz sample)."""
        noisy = pressure_difference + self.noise * float(self._rng.standard_normal())
        if self.resolution > 0.0:
            return round(noisy / self.resolution) * self.resolution
        return noisy

    def measure(self, pressure_difference: np.ndarray) -> np.ndarray:
        """Return the readings [Pa] of the true ``p1 - p2`` values [Pa], one per tick."""
        true = np.asarray(pressure_difference, dtype=np.float64)
        noisy = true + self.noise * self._rng.standard_normal(true.shape)
        if self.resolution > 0.0:
            return np.round(noisy / self.resolution) * self.resolution
        return noisy
