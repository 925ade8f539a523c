"""Scenarios: the tests of a campaign, read from YAML (default: the thesis's chapter 6 matrix).

A run's bag carries its scenario's definition in its metadata; :func:`run_scenario` rebuilds
the :class:`Scenario` from it.
"""

from __future__ import annotations

import math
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
FORCE_PULSE_KEYS = ('start', 'duration', 'force')
"""The numbers of a ``force_pulse`` disturbance: start [s], duration [s], force [N]."""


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
    controller_variants: Mapping[str, tuple[Mapping[str, Any], ...]] = field(
        default_factory=dict)

    def __post_init__(self) -> None:
        """Check the scenario; a bad entry raises ``ValueError`` naming it."""
        where = f'scenario {self.name!r}'
        for key in ('reference', 'metrics', 'load', 'plant'):
            if not isinstance(getattr(self, key), Mapping):
                msg = f'{where}: {key} must be a mapping, got {getattr(self, key)!r}'
                raise ValueError(msg)
        if isinstance(self.duration, bool) or not isinstance(self.duration, int | float):
            msg = f'{where}: duration must be a number of seconds, got {self.duration!r}'
            raise ValueError(msg)
        for name in self.controllers:
            if name not in CONTROLLERS:
                msg = f'{where}: unknown controller {name!r} (known: {", ".join(CONTROLLERS)})'
                raise ValueError(msg)
        self._check_variants(where)
        if self.link not in LINKS:
            msg = f'{where}: link must be one of {LINKS}, got {self.link!r}'
            raise ValueError(msg)
        if not 0 < self.duration <= 3600:
            msg = f'{where}: duration {self.duration} s must be in (0, 3600] s'
            raise ValueError(msg)
        if self.metrics.get('kind') not in METRIC_KINDS:
            msg = f'{where}: metrics.kind must be one of {METRIC_KINDS}'
            raise ValueError(msg)
        for number, pulse in enumerate(self.disturbances, 1):
            _check_force_pulse(f'{where}: disturbance {number}', pulse)
        # Building the parts validates reference, load and plant overrides.
        self.plant_parameters(PlantParameters())
        self.make_reference()

    def _check_variants(self, where: str) -> None:
        """Check ``controller_variants``: a listed controller, a list of parameter mappings."""
        if not isinstance(self.controller_variants, Mapping):
            msg = f'{where}: controller_variants must be a mapping, got ' \
                f'{self.controller_variants!r}'
            raise ValueError(msg)
        for name, variants in self.controller_variants.items():
            if name not in self.controllers:
                msg = (f'{where}: controller_variants: {name!r} is not one of the '
                       f'scenario\'s controllers ({", ".join(self.controllers)})')
                raise ValueError(msg)
            if not isinstance(variants, list | tuple) or not all(
                    isinstance(v, Mapping) and v for v in variants):
                msg = (f'{where}: controller_variants: {name} must be a list of parameter '
                       f'mappings, got {variants!r}')
                raise ValueError(msg)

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
        """Return the (controller, parameters) pairs this scenario runs.

        Sweeps expanded; each of a controller's ``controller_variants`` runs beside it, its
        parameters over the controller's own.
        """
        out: list[tuple[str, dict[str, Any]]] = []
        for name in self.controllers:
            params = dict(self.controller_parameters.get(name, {}))
            sweep = self.controller_sweep.get(name, {})
            if not sweep:
                out.append((name, params))
            else:
                (key, values), *rest = sweep.items()
                if rest:
                    msg = f'scenario {self.name!r}: sweep one parameter per controller'
                    raise ValueError(msg)
                out.extend((name, {**params, key: value}) for value in values)
            out.extend((name, {**params, **variant})
                       for variant in self.controller_variants.get(name, ()))
        return out


def _check_force_pulse(where: str, pulse: object) -> None:
    """Check one disturbance entry; a bad one raises ``ValueError`` naming the key."""
    if not isinstance(pulse, Mapping):
        msg = f'{where}: must be a mapping {{kind: force_pulse, start, duration, force}}'
        raise ValueError(msg)
    if pulse.get('kind') != 'force_pulse':
        msg = f'{where}: kind must be force_pulse, got {pulse.get("kind")!r}'
        raise ValueError(msg)
    if unknown := sorted(set(pulse) - {'kind', *FORCE_PULSE_KEYS}):
        msg = f'{where}: unknown key(s) {", ".join(map(str, unknown))}'
        raise ValueError(msg)
    for key in FORCE_PULSE_KEYS:
        value = pulse.get(key)
        if value is None:
            msg = f'{where}: {key} missing (a force_pulse needs {", ".join(FORCE_PULSE_KEYS)})'
            raise ValueError(msg)
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            msg = f'{where}: {key} must be a finite number, got {value!r}'
            raise ValueError(msg)
    if not pulse['duration'] > 0 or pulse['start'] < 0:
        msg = (f'{where}: needs start >= 0 s and duration > 0 s, got start {pulse["start"]} '
               f'and duration {pulse["duration"]}')
        raise ValueError(msg)


def yaml_error_line(path: Path | str, exc: yaml.YAMLError) -> str:
    """Return a YAML parse error as one line naming the file, line and column."""
    mark = getattr(exc, 'problem_mark', None)
    where = f'line {mark.line + 1}, column {mark.column + 1}: ' if mark is not None else ''
    problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
    return f'{path} is not valid YAML ({where}{problem})'


def load_scenarios(path: str | Path | None = None) -> dict[str, Scenario]:
    """Read and check every scenario of a YAML file (default: the thesis's test matrix).

    Raises:
        ValueError: The file cannot be read, is not YAML, or a scenario is malformed (one
            line naming the file, the scenario and the key).

    """
    path = Path(path) if path is not None else default_scenarios_path()
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        msg = f'cannot read scenarios file {path}: {exc.strerror}'
        raise ValueError(msg) from exc
    except yaml.YAMLError as exc:
        raise ValueError(yaml_error_line(path, exc)) from None
    if not isinstance(data, dict) or not isinstance(data.get('scenarios'), dict):
        msg = f'{path}: expected a mapping with a "scenarios" mapping'
        raise ValueError(msg)
    out = {}
    for name, entry in data['scenarios'].items():
        if not isinstance(entry, dict):
            msg = f'{path}: scenario {name!r} must be a mapping'
            raise ValueError(msg)
        entry = dict(entry)
        for key in ('controllers', 'disturbances'):
            value = entry.get(key, ())
            if not isinstance(value, list | tuple):
                msg = f'{path}: scenario {name!r}: {key} must be a list, got {value!r}'
                raise ValueError(msg)
            entry[key] = tuple(value)
        try:
            out[name] = Scenario(name=name, **entry)
        except TypeError as exc:
            msg = f'{path}: scenario {name!r}: {exc}'
            raise ValueError(msg) from None
        except ValueError as exc:
            raise ValueError(f'{path}: {exc}') from None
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
