"""Scenarios: the tests of a campaign, read from YAML (default: the thesis's chapter 6 matrix).

A run's bag carries its scenario's definition in its metadata; :func:`run_scenario` rebuilds
the :class:`Scenario` from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from eha_controller.reference import Reference, make_reference
from eha_sim.batch.runner import CONTROLLERS, LINKS
from eha_sim.plant.model import PlantParameters, config_path

METRIC_KINDS = ('step', 'sine', 'drift', 'disturbance')
"""How a scenario's runs are measured (``eha_sim.campaign.measurement``)."""
THESIS_TABLES = tuple(f'6.{i}' for i in range(1, 15))
"""The thesis's chapter 6 tables, in its order."""


def default_scenarios_path() -> Path:
    """Return the shipped thesis scenarios file, ``config/scenarios/thesis.yaml``."""
    return config_path('scenarios/thesis.yaml')


@dataclass(frozen=True)
class Scenario:
    """One test of the matrix (see the header of ``config/scenarios/thesis.yaml``)."""

    name: str
    title: str
    controllers: tuple[str, ...]
    start_position: float
    reference: Mapping[str, Any]
    duration: float
    metrics: Mapping[str, Any]
    table: str | None = None
    load: Mapping[str, Any] = field(default_factory=dict)
    plant: Mapping[str, Any] = field(default_factory=dict)
    link: str = 'digital'
    disturbances: tuple[Mapping[str, Any], ...] = ()
    controller_parameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    controller_sweep: Mapping[str, Mapping[str, list[Any]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Check the scenario; a bad entry raises ``ValueError`` naming it."""
        where = f'scenario {self.name!r}'
        for name in self.controllers:
            if name not in CONTROLLERS:
                msg = f'{where}: unknown controller {name!r} (known: {", ".join(CONTROLLERS)})'
                raise ValueError(msg)
        if self.link not in LINKS:
            msg = f'{where}: link must be one of {LINKS}, got {self.link!r}'
            raise ValueError(msg)
        if not 0 < self.duration <= 3600:
            msg = f'{where}: duration {self.duration} s must be in (0, 3600] s'
            raise ValueError(msg)
        if self.metrics.get('kind') not in METRIC_KINDS:
            msg = f'{where}: metrics.kind must be one of {METRIC_KINDS}'
            raise ValueError(msg)
        for pulse in self.disturbances:
            if pulse.get('kind') != 'force_pulse':
                msg = f'{where}: disturbance kind must be force_pulse, got {pulse.get("kind")!r}'
                raise ValueError(msg)
        # Building the parts validates reference, load and plant overrides.
        self.plant_parameters(PlantParameters())
        self.make_reference()

    def make_reference(self) -> Reference:
        """Build the reference generator of this scenario (``hold``: the start position)."""
        spec = dict(self.reference)
        kind = spec.pop('kind', None)
        if kind == 'hold':
            spec.setdefault('position', self.start_position)
        elif kind == 'step':
            spec.setdefault('start_position', self.start_position)
        try:
            return make_reference(kind, **spec)
        except ValueError as exc:
            msg = f'scenario {self.name!r}: reference: {exc}'
            raise ValueError(msg) from exc

    def plant_parameters(self, base: PlantParameters) -> PlantParameters:
        """Return ``base`` with this scenario's start, load, link and plant overrides."""
        values = dict(self.plant)
        values['initial_position'] = self.start_position
        values['input_mode'] = self.link
        load = dict(self.load)
        if load.pop('spring', False):
            values['spring_attached'] = True
            values['spring_contact_position'] = load.pop('spring_contact_position',
                                                         self.start_position)
        if 'bias_force' in load:
            values['bias_force'] = load.pop('bias_force')
        if load:
            msg = f'scenario {self.name!r}: unknown load keys {sorted(load)}'
            raise ValueError(msg)
        try:
            return replace(base, **values)
        except TypeError as exc:
            msg = f'scenario {self.name!r}: bad plant override: {exc}'
            raise ValueError(msg) from exc

    def runs(self) -> list[tuple[str, dict[str, Any]]]:
        """Return the (controller, parameters) pairs this scenario runs, sweeps expanded."""
        out: list[tuple[str, dict[str, Any]]] = []
        for name in self.controllers:
            params = dict(self.controller_parameters.get(name, {}))
            sweep = self.controller_sweep.get(name, {})
            if not sweep:
                out.append((name, params))
                continue
            (key, values), *rest = sweep.items()
            if rest:
                msg = f'scenario {self.name!r}: sweep one parameter per controller'
                raise ValueError(msg)
            out.extend((name, {**params, key: value}) for value in values)
        return out


def load_scenarios(path: str | Path | None = None) -> dict[str, Scenario]:
    """Read scenarios from YAML (default: the thesis's test matrix)."""
    path = Path(path) if path is not None else default_scenarios_path()
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        msg = f'cannot read scenarios file {path}: {exc.strerror}'
        raise ValueError(msg) from exc
    if not isinstance(data, dict) or not isinstance(data.get('scenarios'), dict):
        msg = f'{path}: expected a mapping with a "scenarios" mapping'
        raise ValueError(msg)
    out = {}
    for name, entry in data['scenarios'].items():
        if not isinstance(entry, dict):
            msg = f'{path}: scenario {name!r} must be a mapping'
            raise ValueError(msg)
        entry = dict(entry)
        entry['controllers'] = tuple(entry.get('controllers', ()))
        entry['disturbances'] = tuple(entry.get('disturbances', ()))
        try:
            out[name] = Scenario(name=name, **entry)
        except TypeError as exc:
            msg = f'{path}: scenario {name!r}: {exc}'
            raise ValueError(msg) from exc
    return out


def run_scenario(metadata: Mapping[str, Any]) -> Scenario:
    """Rebuild a run's scenario from its metadata (checked as the batch runner checks it)."""
    definition = metadata['scenario_definition']
    return Scenario(
        name=metadata['scenario'], title=metadata.get('title', ''),
        controllers=(metadata['controller'],), table=metadata.get('table'),
        start_position=definition['start_position'], reference=definition['reference'],
        duration=definition['duration'], metrics=definition['metrics'],
        load=definition.get('load', {}), link=metadata.get('link', 'digital'),
        disturbances=tuple(definition.get('disturbances', ())),
    )


def variant_name(controller: str, parameters: dict[str, Any]) -> str:
    """Return the directory name of a controller variant, e.g. ``nonlinear_pi_ki500``."""
    return controller + ''.join(f'_{k}{v:g}' if isinstance(v, float) else f'_{k}{v}'
                                for k, v in sorted(parameters.items()))
