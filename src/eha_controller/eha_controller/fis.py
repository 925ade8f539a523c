"""Read and write Sugeno and Mamdani systems as MATLAB ``.fis`` text files and as YAML.

The ``.fis`` format is the MATLAB Fuzzy Logic Toolbox text format: ``[System]``,
``[Input<n>]``, ``[Output<n>]`` and ``[Rules]`` sections of ``key=value`` lines (blank
lines, indentation, spaces around ``=`` and ``:`` and ``#``/``%`` comment lines allowed),
membership functions written ``MF1='large':'gaussmf',[sigma c]`` and rules written
``1 2, 1 (1) : 1`` (input set indices, output function indices, weight, connection 1 = AND,
2 = OR; index 0 = not used, negative = NOT), their numbers integers or integer-valued
decimals such as ``1.000``, as MATLAB's ``readfis`` reads them. ``ImpMethod`` and
``AggMethod`` do not enter Sugeno inference; for Sugeno systems they are accepted on reading
and written as ``prod``/``sum``.

Beyond MATLAB: Octave's and fuzzylite's t-norms/s-norms (``einstein_product``,
``hamacher_sum``... see :data:`~eha_controller.fuzzy.T_NORMS`), fuzzylite's membership
functions (``rampmf``, ``cosinemf``, ``discretemf``...), fuzzylite's Sugeno ``function``
output (``MF1='f':'function',[sin(x)/x]``, compiled safely by
:func:`~eha_controller.fuzzy.compile_formula`) and Octave's hedges in premise indices
(``1.3`` = "extremely" set 1: the fractional part times 10 is the power, ``-2.05`` = not
somewhat set 2). Custom method names and hedges on consequents are refused with the file,
line and text.

The YAML form holds the same model with names instead of indices; it can also express rules
with several terms on one input (the thesis floodlight example), which ``.fis`` cannot.
A rule's negated Mamdani consequents are listed under ``then_not``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .fuzzy import (
    DEFUZZ_METHODS,
    MAMDANI_DEFUZZ_METHODS,
    S_NORMS,
    T_NORMS,
    FuzzySystem,
    InputVariable,
    MamdaniSystem,
    MembershipFunction,
    OutputFunction,
    OutputVariable,
    Rule,
    SugenoSystem,
    Term,
    compile_formula,
)

PACKAGE = 'eha_controller'
EHA_FIS = 'eha_fuzzy.fis'

T = TypeVar('T')

_SECTION = re.compile(r'^\[(?P<name>[A-Za-z]+)(?P<number>\d*)\]$')
_KEY_VALUE = re.compile(r'^(?P<key>[A-Za-z]+)\s*=\s*(?P<value>.*)$')
_MF = re.compile(
    r"^MF(?P<number>\d+)\s*=\s*'(?P<name>[^']*)'\s*:\s*'(?P<kind>[^']*)'\s*,"
    r'\s*\[(?P<params>[^\]]*)\]$'
)
_RULE = re.compile(
    r'^(?P<antecedent>[-+\d.\s]+?)\s*,\s*(?P<consequent>[-+\d.\s]+?)\s*'
    r'\(\s*(?P<weight>[^)]*?)\s*\)\s*:\s*(?P<connection>[\d.]+)$'
)
_COMMENT = ('%', '#')


class FisFormatError(ValueError):
    """Malformed ``.fis`` or YAML fuzzy system; the message names the source and line."""


def _fail(source: str, line: int | None, message: str) -> FisFormatError:
    where = f'{source}:{line}' if line is not None else source
    return FisFormatError(f'{where}: {message}')


def _checked(source: str, line: int | None, build: Callable[[], T]) -> T:
    """Run a model constructor, reporting its ValueError at ``source:line``."""
    try:
        return build()
    except FisFormatError:
        raise
    except ValueError as error:
        raise _fail(source, line, str(error)) from None


class _Section:
    def __init__(self, name: str, line: int) -> None:
        self.name = name
        self.line = line
        self.values: dict[str, tuple[str, int]] = {}
        self.mfs: list[tuple[re.Match[str], int]] = []
        self.rules: list[tuple[str, int]] = []


def _sections(text: str, source: str) -> Iterator[_Section]:
    current: _Section | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith(_COMMENT):
            continue
        header = _SECTION.match(line)
        if header:
            if current is not None:
                yield current
            current = _Section(header['name'] + header['number'], number)
            continue
        if current is None:
            raise _fail(source, number, f'text before the first [Section]: {line!r}')
        if current.name == 'Rules':
            current.rules.append((line, number))
        elif line.startswith('MF') and (mf := _MF.match(line)):
            current.mfs.append((mf, number))
        elif kv := _KEY_VALUE.match(line):
            if kv['key'] in current.values:
                raise _fail(source, number, f'duplicate key {kv["key"]!r}')
            current.values[kv['key']] = (kv['value'].strip(), number)
        else:
            raise _fail(source, number, f'cannot parse line in [{current.name}]: {line!r}')
    if current is not None:
        yield current


def _get(section: _Section, key: str, source: str) -> tuple[str, int]:
    if key not in section.values:
        raise _fail(source, section.line, f'[{section.name}] lacks {key}=')
    return section.values[key]


def _string(section: _Section, key: str, source: str) -> str:
    value, line = _get(section, key, source)
    if len(value) < 2 or value[0] != "'" or value[-1] != "'":
        raise _fail(source, line, f"{key} must be a quoted string like '...', got {value}")
    return value[1:-1]


def _as_integer(text: str) -> int:
    """Read an integer written as ``2`` or ``2.000``; ValueError otherwise."""
    value = float(text)
    if not value.is_integer():
        raise ValueError(text)
    return int(value)


def _integer(section: _Section, key: str, source: str) -> int:
    value, line = _get(section, key, source)
    try:
        count = _as_integer(value)
    except ValueError:
        raise _fail(source, line, f'{key} must be an integer, got {value!r}') from None
    if count < 0:
        raise _fail(source, line, f'{key} must not be negative, got {value!r}')
    return count


def _hedged_index(text: str) -> tuple[int, float]:
    """Read an Octave premise index ``[-]m[.dd]``: (signed set index, hedge power).

    As Octave's ``get_mf_index_and_hedge``: the set is ``fix(|v|)``, the power
    ``round(100 (|v| - fix(|v|))) / 10`` (0: none), negative = NOT after the hedge.
    """
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    magnitude = abs(value)
    whole = math.floor(magnitude)
    if whole == 0 and magnitude != 0:
        raise ValueError(text)
    hedge = round(100 * (magnitude - whole)) / 10
    return (-whole if value < 0 else whole), float(hedge)


def _numbers(text: str, source: str, line: int, what: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.replace(',', ' ').split())
    except ValueError:
        raise _fail(source, line, f'{what}: not a list of numbers: [{text}]') from None


def _vector(section: _Section, key: str, source: str, length: int) -> tuple[float, ...]:
    value, line = _get(section, key, source)
    if not (value.startswith('[') and value.endswith(']')):
        raise _fail(source, line, f'{key} must be a vector like [0 1], got {value}')
    numbers = _numbers(value[1:-1], source, line, key)
    if len(numbers) != length:
        raise _fail(source, line, f'{key} needs {length} numbers, got {len(numbers)}')
    return numbers


def _variable_mfs(
    section: _Section, source: str, build: Callable[[str, str, tuple[float, ...]], T],
    input_names: list[str] | None = None,
) -> tuple[T, ...]:
    count = _integer(section, 'NumMFs', source)
    if len(section.mfs) != count:
        raise _fail(
            source, section.line,
            f'[{section.name}] declares NumMFs={count} but lists {len(section.mfs)} MF lines',
        )
    mfs = []
    for expected, (match, line) in enumerate(section.mfs, start=1):
        if int(match['number']) != expected:
            raise _fail(source, line, f'expected MF{expected}, got MF{match["number"]}')
        if input_names is not None and match['kind'] == 'function':
            formula = match['params']
            try:
                compile_formula(formula, input_names)
            except ValueError as error:
                raise _fail(source, line, f"MF{expected} ('function'): {error}") from None
            mfs.append(_checked(source, line, lambda m=match, f=formula: OutputFunction(
                m['name'], 'function', (), f)))
            continue
        params = _numbers(match['params'], source, line,
                          f"MF{expected} ('{match['kind']}') parameters")
        mfs.append(
            _checked(source, line, lambda m=match, p=params: build(m['name'], m['kind'], p))
        )
    return tuple(mfs)


def _rule(
    text: str, line: int, source: str, input_sizes: list[int], output_sizes: list[int],
    mamdani: bool,
) -> Rule:
    match = _RULE.match(text)
    if not match:
        raise _fail(source, line, f"cannot parse rule {text!r}, expected like '1 2, 1 (1) : 1'")
    try:
        hedged = [_hedged_index(v) for v in match['antecedent'].split()]
        antecedent = [index for index, _ in hedged]
        out_hedged = [_hedged_index(v) for v in match['consequent'].split()]
        consequent = [index for index, _ in out_hedged]
        connection_number = _as_integer(match['connection'])
    except ValueError as error:
        raise _fail(source, line, f'rule {text!r}: index {error} is not an integer (set '
                    'indices; Octave hedges such as 1.3 are read on inputs only)') from None
    try:
        weight = float(match['weight'])
    except ValueError:
        raise _fail(source, line, f'rule {text!r}: weight {match["weight"]!r} is not a '
                    'number') from None
    if len(antecedent) != len(input_sizes):
        raise _fail(source, line, f'rule has {len(antecedent)} input indices for '
                    f'{len(input_sizes)} inputs')
    if len(consequent) != len(output_sizes):
        raise _fail(source, line, f'rule has {len(consequent)} output indices for '
                    f'{len(output_sizes)} outputs')
    if not mamdani and any(index < 0 for index in consequent):
        raise _fail(source, line, 'negated outputs are not defined for Sugeno systems')
    if mamdani and any(h for _, h in out_hedged):
        raise _fail(source, line, f'rule {text!r}: hedges on Mamdani consequents are not '
                    'supported (Octave hedges are read on inputs and Sugeno outputs)')
    for kind, indices, sizes in (('Input', antecedent, input_sizes),
                                 ('Output', consequent, output_sizes)):
        for k, (index, size) in enumerate(zip(indices, sizes, strict=True), start=1):
            if abs(index) > size:
                raise _fail(source, line, f'rule refers to membership function {abs(index)} '
                            f'of [{kind}{k}], which has {size}')
    connection = {1: 'and', 2: 'or'}.get(connection_number)
    if connection is None:
        raise _fail(source, line, f'connection must be 1 (AND) or 2 (OR), got '
                    f'{match["connection"]}')
    if not any(antecedent):
        raise _fail(source, line, f'rule {text!r} has no premise (every input index is 0)')
    terms = tuple(
        Term(i, abs(index) - 1, index < 0, hedged[i][1])
        for i, index in enumerate(antecedent) if index != 0
    )
    negated = tuple(k for k, index in enumerate(consequent) if index < 0)
    return _checked(
        source, line,
        lambda: Rule(terms, tuple(abs(i) - 1 if i else None for i in consequent), weight,
                     connection, negated, tuple(h for _, h in out_hedged)),
    )


_SUGENO_METHODS = {
    'AndMethod': tuple(T_NORMS), 'OrMethod': tuple(S_NORMS), 'DefuzzMethod': DEFUZZ_METHODS,
}
_MAMDANI_METHODS = {
    'AndMethod': tuple(T_NORMS), 'OrMethod': tuple(S_NORMS), 'ImpMethod': tuple(T_NORMS),
    'AggMethod': tuple(S_NORMS), 'DefuzzMethod': MAMDANI_DEFUZZ_METHODS,
}


def _methods(system: _Section, source: str, allowed: dict[str, tuple[str, ...]]
             ) -> dict[str, str]:
    methods = {}
    for key, names in allowed.items():
        name = _string(system, key, source)
        if name.lower() not in names:
            raise _fail(source, system.values[key][1],
                        f'{key}={name!r} is not supported, expected one of {list(names)} '
                        "(MATLAB's, Octave's and fuzzylite's built-in methods; custom "
                        'functions cannot be evaluated)')
        methods[key] = name.lower()
    return methods


def parse_fis(text: str, source: str = '<fis>') -> FuzzySystem:
    """Parse MATLAB ``.fis`` text into a :class:`SugenoSystem` or :class:`MamdaniSystem`."""
    sections: dict[str, _Section] = {}
    for section in _sections(text, source):
        if section.name in sections:
            raise _fail(source, section.line, f'duplicate section [{section.name}]')
        sections[section.name] = section
    if 'System' not in sections:
        raise _fail(source, 1, 'missing [System] section')
    system = sections['System']
    kind = _string(system, 'Type', source).lower()
    if kind not in ('sugeno', 'mamdani'):
        raise _fail(source, system.values['Type'][1],
                    f"Type must be 'mamdani' or 'sugeno', got {kind!r}")
    mamdani = kind == 'mamdani'
    m = _methods(system, source, _MAMDANI_METHODS if mamdani else _SUGENO_METHODS)
    n_inputs = _integer(system, 'NumInputs', source)
    n_outputs = _integer(system, 'NumOutputs', source)
    n_rules = _integer(system, 'NumRules', source)
    inputs = []
    for i in range(1, n_inputs + 1):
        if f'Input{i}' not in sections:
            raise _fail(source, system.values['NumInputs'][1],
                        f'NumInputs={n_inputs} but [Input{i}] is missing')
        sec = sections[f'Input{i}']
        inputs.append(_checked(source, sec.line, lambda s=sec: InputVariable(
            _string(s, 'Name', source), _vector(s, 'Range', source, 2),
            _variable_mfs(s, source, MembershipFunction),
        )))
    outputs = []
    output_type = MembershipFunction if mamdani else OutputFunction
    input_names = None if mamdani else [v.name for v in inputs]
    for i in range(1, n_outputs + 1):
        if f'Output{i}' not in sections:
            raise _fail(source, system.values['NumOutputs'][1],
                        f'NumOutputs={n_outputs} but [Output{i}] is missing')
        sec = sections[f'Output{i}']
        outputs.append(_checked(source, sec.line, lambda s=sec: OutputVariable(
            _string(s, 'Name', source), _vector(s, 'Range', source, 2),
            _variable_mfs(s, source, output_type, input_names),
        )))
    extra = sorted(set(sections) - {'System', 'Rules'}
                   - {f'Input{i}' for i in range(1, n_inputs + 1)}
                   - {f'Output{i}' for i in range(1, n_outputs + 1)})
    if extra:
        raise _fail(source, sections[extra[0]].line, f'unexpected section [{extra[0]}]')
    rule_lines = sections['Rules'].rules if 'Rules' in sections else []
    if len(rule_lines) != n_rules:
        raise _fail(source, system.values['NumRules'][1],
                    f'NumRules={n_rules} but {len(rule_lines)} rule lines follow')
    sizes = [len(v.mfs) for v in inputs], [len(v.mfs) for v in outputs]
    rules = tuple(_rule(t, n, source, *sizes, mamdani) for t, n in rule_lines)
    name = _string(system, 'Name', source)
    if mamdani:
        return _checked(source, system.line, lambda: MamdaniSystem(
            name, tuple(inputs), tuple(outputs), rules, m['AndMethod'], m['OrMethod'],
            m['ImpMethod'], m['AggMethod'], m['DefuzzMethod'],
        ))
    return _checked(source, system.line, lambda: SugenoSystem(
        name, tuple(inputs), tuple(outputs), rules, m['AndMethod'], m['OrMethod'],
        m['DefuzzMethod'],
    ))


def _number(value: float) -> str:
    """Shortest text that reads back as exactly ``value``."""
    return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)


def _vector_text(values: tuple[float, ...]) -> str:
    return '[' + ' '.join(_number(v) for v in values) + ']'


def _quoted(name: str, what: str) -> str:
    if "'" in name:
        raise ValueError(f'{what} {name!r} contains a quote, which .fis cannot hold')
    return f"'{name}'"


def _hedge_text(hedge: float, number: int) -> str:
    """Return the fractional part of an Octave index for ``hedge`` (``2`` -> ``.20``)."""
    hundredths = round(hedge * 10)
    if not 0 < hundredths < 100 or abs(hundredths - hedge * 10) > 1e-9:
        raise ValueError(f'rule {number}: hedge {hedge} cannot be written in .fis (powers '
                         '0.1 to 9.9 in steps of 0.1)')
    return f'.{hundredths:02d}'


def format_fis(system: FuzzySystem) -> str:
    """Return MATLAB ``.fis`` text for ``system`` (integers written as integers).

    Raises ValueError for rules with more than one term on the same input.
    """
    mamdani = isinstance(system, MamdaniSystem)
    imp, agg = (system.imp_method, system.agg_method) if mamdani else ('prod', 'sum')
    lines = [
        '[System]',
        f'Name={_quoted(system.name, "system name")}',
        f"Type='{system.kind}'",
        'Version=2.0',
        f'NumInputs={len(system.inputs)}',
        f'NumOutputs={len(system.outputs)}',
        f'NumRules={len(system.rules)}',
        f"AndMethod='{system.and_method}'",
        f"OrMethod='{system.or_method}'",
        f"ImpMethod='{imp}'",
        f"AggMethod='{agg}'",
        f"DefuzzMethod='{system.defuzz_method}'",
    ]
    for kind, variables in (('Input', system.inputs), ('Output', system.outputs)):
        for i, var in enumerate(variables, start=1):
            lines += ['', f'[{kind}{i}]', f'Name={_quoted(var.name, "variable name")}',
                      f'Range={_vector_text(var.range)}', f'NumMFs={len(var.mfs)}']
            lines += [
                f'MF{j}={_quoted(mf.name, "set name")}:{_quoted(mf.kind, "type")},'
                + (f'[{mf.formula}]' if getattr(mf, 'kind', '') == 'function'
                   else _vector_text(mf.params))
                for j, mf in enumerate(var.mfs, start=1)
            ]
    lines += ['', '[Rules]']
    for number, rule in enumerate(system.rules, start=1):
        indices: list[int | str] = [0] * len(system.inputs)
        for term in rule.antecedent:
            if indices[term.input]:
                raise ValueError(
                    f'rule {number} has two terms on input '
                    f'{system.inputs[term.input].name!r}; .fis holds one per input'
                )
            indices[term.input] = -(term.mf + 1) if term.negated else term.mf + 1
            if term.hedge:
                sign = '-' if term.negated else ''
                indices[term.input] = f'{sign}{term.mf + 1}{_hedge_text(term.hedge, number)}'
        outputs = []
        for k, i in enumerate(rule.consequent):
            index = str(0 if i is None else -(i + 1) if k in rule.negated_outputs else i + 1)
            if rule.output_hedges and rule.output_hedges[k] and i is not None:
                index += _hedge_text(rule.output_hedges[k], number)
            outputs.append(index)
        consequent = ' '.join(outputs)
        connection = 1 if rule.connection == 'and' else 2
        lines.append(f'{" ".join(map(str, indices))}, {consequent} '
                     f'({_number(rule.weight)}) : {connection}')
    return '\n'.join(lines) + '\n'


def _yaml_float(value: Any, where: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise FisFormatError(f'{where}: expected a number, got {value!r}') from None


def _yaml_key(mapping: Any, key: str, where: str) -> Any:
    if not isinstance(mapping, dict):
        raise FisFormatError(f'{where}: expected a mapping, got {type(mapping).__name__}')
    if key not in mapping:
        raise FisFormatError(f'{where}: missing {key!r}')
    return mapping[key]


def _yaml_list(value: Any, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise FisFormatError(f'{where}: expected a list, got {type(value).__name__}')
    return value


def _yaml_variable(
    data: Any, where: str, var_type: type[T], mf_type: type[Any]
) -> T:
    name = str(_yaml_key(data, 'name', where))
    span = _yaml_list(_yaml_key(data, 'range', where), f'{where}.range')
    if len(span) != 2:
        raise FisFormatError(f'{where}.range: needs [min, max]')
    mfs = []
    for j, mf in enumerate(_yaml_list(_yaml_key(data, 'mfs', where), f'{where}.mfs')):
        at = f'{where}.mfs[{j}]'
        params = tuple(
            _yaml_float(p, f'{at}.params')
            for p in _yaml_list(_yaml_key(mf, 'params', at), f'{at}.params')
        )
        extra = {'formula': str(mf['formula'])} if isinstance(mf, dict) and 'formula' in mf \
            else {}
        mfs.append(_checked(at, None, lambda m=mf, a=at, p=params, e=extra: mf_type(
            str(_yaml_key(m, 'name', a)), str(_yaml_key(m, 'type', a)), p, **e)))
    return _checked(where, None, lambda: var_type(
        name, tuple(_yaml_float(v, f'{where}.range') for v in span), tuple(mfs)))


def _index(names: list[str], name: Any, where: str, what: str) -> int:
    if name not in names:
        raise FisFormatError(f'{where}: unknown {what} {name!r}, expected one of {names}')
    return names.index(name)


def parse_yaml(text: str, source: str = '<yaml>') -> FuzzySystem:
    """Parse the YAML form (see :func:`format_yaml`) into a Sugeno or Mamdani system."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise FisFormatError(f'{source}: invalid YAML: {error}') from None
    kind = str(_yaml_key(data, 'type', source))
    if kind not in ('sugeno', 'mamdani'):
        raise FisFormatError(f"{source}: type must be 'mamdani' or 'sugeno', got {kind!r}")
    mamdani = kind == 'mamdani'
    inputs = [
        _yaml_variable(v, f'{source}: inputs[{i}]', InputVariable, MembershipFunction)
        for i, v in enumerate(_yaml_list(_yaml_key(data, 'inputs', source), 'inputs'))
    ]
    outputs = [
        _yaml_variable(v, f'{source}: outputs[{i}]', OutputVariable,
                       MembershipFunction if mamdani else OutputFunction)
        for i, v in enumerate(_yaml_list(_yaml_key(data, 'outputs', source), 'outputs'))
    ]
    input_names = [v.name for v in inputs]
    output_names = [v.name for v in outputs]
    rules = []
    for r, rule in enumerate(_yaml_list(_yaml_key(data, 'rules', source), 'rules')):
        where = f'{source}: rules[{r}]'
        terms = []
        for term in _yaml_list(_yaml_key(rule, 'if', where), f'{where}.if'):
            i = _index(input_names, _yaml_key(term, 'input', f'{where}.if'), where, 'input')
            mf_names = [mf.name for mf in inputs[i].mfs]
            j = _index(mf_names, _yaml_key(term, 'mf', f'{where}.if'), where, 'set')
            hedge = _yaml_float(term.get('hedge', 0.0), f'{where}.hedge')
            terms.append(_checked(where, None, lambda i=i, j=j, t=term, h=hedge: Term(
                i, j, bool(t.get('not', False)), h)))
        then = _yaml_key(rule, 'then', where)
        if not isinstance(then, dict):
            raise FisFormatError(f'{where}.then: expected a mapping output: function')
        for name in then:
            _index(output_names, name, where, 'output')
        consequent = tuple(
            _index([f.name for f in out.mfs], then[out.name], where, 'output function')
            if out.name in then else None
            for out in outputs
        )
        negated = tuple(
            _index(output_names, name, where, 'output')
            for name in _yaml_list(rule.get('then_not', []), f'{where}.then_not')
        )
        weight = _yaml_float(rule.get('weight', 1.0), f'{where}.weight')
        connection = str(rule.get('connection', 'and'))
        rules.append(_checked(where, None, lambda t=tuple(terms), c=consequent, w=weight,
                              k=connection, n=negated: Rule(t, c, w, k, n)))
    if mamdani:
        return _checked(source, None, lambda: MamdaniSystem(
            str(_yaml_key(data, 'name', source)), tuple(inputs), tuple(outputs), tuple(rules),
            str(data.get('and_method', 'min')), str(data.get('or_method', 'max')),
            str(data.get('imp_method', 'min')), str(data.get('agg_method', 'max')),
            str(data.get('defuzz_method', 'centroid')),
        ))
    return _checked(source, None, lambda: SugenoSystem(
        str(_yaml_key(data, 'name', source)), tuple(inputs), tuple(outputs), tuple(rules),
        str(data.get('and_method', 'min')), str(data.get('or_method', 'max')),
        str(data.get('defuzz_method', 'wtaver')),
    ))


def format_yaml(system: FuzzySystem) -> str:
    """Return the YAML form of ``system``."""

    def variable(var: InputVariable | OutputVariable) -> dict[str, Any]:
        return {
            'name': var.name,
            'range': list(var.range),
            'mfs': [{'name': mf.name, 'type': mf.kind, 'params': list(mf.params)}
                    | ({'formula': mf.formula} if getattr(mf, 'formula', '') else {})
                    for mf in var.mfs],
        }

    rules = []
    for rule in system.rules:
        terms = []
        for term in rule.antecedent:
            entry: dict[str, Any] = {
                'input': system.inputs[term.input].name,
                'mf': system.inputs[term.input].mfs[term.mf].name,
            }
            if term.negated:
                entry['not'] = True
            if term.hedge:
                entry['hedge'] = term.hedge
            terms.append(entry)
        then = {
            out.name: out.mfs[index].name
            for out, index in zip(system.outputs, rule.consequent, strict=True)
            if index is not None
        }
        entry = {'if': terms, 'then': then, 'weight': rule.weight,
                 'connection': rule.connection}
        if rule.negated_outputs:
            entry['then_not'] = [system.outputs[k].name for k in rule.negated_outputs]
        rules.append(entry)
    data: dict[str, Any] = {
        'name': system.name,
        'type': system.kind,
        'and_method': system.and_method,
        'or_method': system.or_method,
    }
    if isinstance(system, MamdaniSystem):
        data.update(imp_method=system.imp_method, agg_method=system.agg_method)
    data.update({
        'defuzz_method': system.defuzz_method,
        'inputs': [variable(v) for v in system.inputs],
        'outputs': [variable(v) for v in system.outputs],
        'rules': rules,
    })
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def load_system(path: str | Path) -> FuzzySystem:
    """Read a ``.fis`` or ``.yaml``/``.yml`` file."""
    path = Path(path)
    text = path.read_text(encoding='utf-8')
    if path.suffix == '.fis':
        return parse_fis(text, str(path))
    if path.suffix in ('.yaml', '.yml'):
        return parse_yaml(text, str(path))
    raise ValueError(f'{path}: unknown fuzzy system file type, expected .fis, .yaml or .yml')


def save_system(system: FuzzySystem, path: str | Path) -> None:
    """Write ``system`` as ``.fis`` or YAML according to the file suffix."""
    path = Path(path)
    if path.suffix == '.fis':
        text = format_fis(system)
    elif path.suffix in ('.yaml', '.yml'):
        text = format_yaml(system)
    else:
        raise ValueError(f'{path}: unknown fuzzy system file type, expected .fis, .yaml or .yml')
    path.write_text(text, encoding='utf-8')


def config_path(filename: str = EHA_FIS) -> Path:
    """Return a shipped config file: the installed share directory, else the source tree.

    The installed copy is found through ``ament_index_python`` when it is importable and the
    package is on ``AMENT_PREFIX_PATH``; otherwise ``config/`` beside this package's source.
    """
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'config' / filename)
    except (ImportError, LookupError, OSError):
        pass
    candidates.append(Path(__file__).resolve().parents[1] / 'config' / filename)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f'{filename} not found; looked in {", ".join(str(c) for c in candidates)}'
    )
