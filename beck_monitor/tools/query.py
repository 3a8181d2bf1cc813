"""Command-line critical-load queries: ``query`` or ``python -m beck_monitor.tools.query``.

Dimensionless case::

    query --kappa 10 --mass 0.5:0.3 --support 0.8:rigid --json

Physical case, from the node's parameter file::

    query --params config/monitor.yaml --thrust 2.0e5 --payload-position 4.0 --json

Batch of dimensionless cases, one JSON object a line in and out; the case options given on the
command line are every line's defaults, and a line's own keys win::

    query --batch cases.jsonl --p-max 60

A case is a mapping of the keys in ``CASE_KEYS``: a batch line, or the options named after
them. One checker per key serves both, so a key added there is a flag and a batch key at once.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
import json
import math
import os
import sys
from typing import Any, BinaryIO, TextIO, TYPE_CHECKING

from beck_monitor.core.params import (
    inert,
    load_params_file,
    model_settings_from,
    physical_ranges_from,
    SPECS,
    validate,
    vehicle_from,
)
from beck_monitor.core.strict_json import dumps
from beck_monitor.engine.column import Column, damping_refusal, PointMass, RANGE_LIMITS, Support
from beck_monitor.engine.quantities import significant
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.tools import cli

if TYPE_CHECKING:
    from beck_monitor.engine.assessment import Assessment, FullModelMaker
    from beck_monitor.engine.model import StructuralModel
    from beck_monitor.engine.stability import StabilityResult

# The engine (numpy, scipy) is imported where a case is solved, after the arguments are
# checked: a refusal does not wait for it.


# -- a case: checked keys, the same for a batch line and the command line -------------------


def _coefficient(value: Any, name: str) -> float:
    return cli.number(value, name, 0.0, cli.MAX_COEFFICIENT)


def _entries(value: Any, name: str, parse: Callable[[Any, str], Any]) -> tuple[Any, ...]:
    if not isinstance(value, list):
        raise ValueError(f'{name} must be a list of entries, got {cli.shown(value)}')
    if len(value) > cli.MAX_ATTACHMENTS:
        raise ValueError(f'{name}: at most {cli.MAX_ATTACHMENTS} entries, got {len(value)}')
    return tuple(parse(entry, f'{name} {i + 1}') for i, entry in enumerate(value))


def _mass(entry: Any, name: str) -> PointMass:
    if not isinstance(entry, list) or len(entry) not in (2, 3):
        raise ValueError(
            f'{name} must be [xi, ratio] or [xi, ratio, rotary], got {cli.shown(entry)}'
        )
    xi = cli.number(entry[0], f'{name}: mass position xi', 0.0, 1.0)
    ratio = cli.number(entry[1], f'{name}: mass ratio', 0.0, cli.MAX_COEFFICIENT)
    rotary = (
        0.0
        if len(entry) == 2
        else cli.number(entry[2], f'{name}: rotary inertia ratio', 0.0, cli.MAX_COEFFICIENT)
    )
    return PointMass(xi, ratio, rotary)


def _support(entry: Any, name: str) -> Support:
    if not isinstance(entry, list) or len(entry) != 2:
        raise ValueError(
            f'{name} must be [xi, stiffness] or [xi, "rigid"], got {cli.shown(entry)}'
        )
    xi = cli.number(entry[0], f'{name}: support position xi', 0.0, 1.0)
    if isinstance(entry[1], str) and entry[1].strip().lower() == 'rigid':
        return Support(xi, math.inf)
    return Support(
        xi, cli.number(entry[1], f'{name}: support stiffness', 0.0, cli.MAX_SUPPORT_STIFFNESS)
    )


# What the range options are called together in messages (each is named on its own).
FLAG_OF_RANGES = '--*-range'


def _ranges(value: Any, name: str) -> dict[str, tuple[float, float]]:
    """A ``ranges`` mapping {parameter: [lo, hi]}, checked; the engine reads it as it is."""
    if not isinstance(value, dict) or not value:
        raise ValueError(
            f'{name} must be an object of parameter: [lo, hi] (parameters: '
            f'{", ".join(RANGE_LIMITS)}), got {cli.shown(value)}'
        )
    checked = {}
    for key, pair in value.items():
        label = f'--{key.replace("_", "-")}-range' if name == FLAG_OF_RANGES else f'{name}: {key}'
        if key not in RANGE_LIMITS:
            raise ValueError(
                f'{name}: unknown parameter {cli.shown(key)} (known: {", ".join(RANGE_LIMITS)})'
            )
        if not isinstance(pair, list) or len(pair) != 2:
            raise ValueError(f'{label} must be [lo, hi], got {cli.shown(pair)}')
        lo, hi = (cli.number(end, label, 0.0, RANGE_LIMITS[key]) for end in pair)
        if lo > hi:
            raise ValueError(f'{label} must have lo <= hi, got {cli.shown(pair)}')
        checked[key] = (lo, hi)
    return checked


def _damping(value: float, name: str) -> float:
    """A damping, refused between zero and ``column.DAMPING_FLOOR``."""
    refusal = damping_refusal(value)
    if refusal:
        raise ValueError(f'{name}: {value:.4g} {refusal}')
    return value


# Each checker takes the value and the name to call it by (the batch key, or the option).
CASE_KEYS: dict[str, Callable[[Any, str], Any]] = {
    'kappa': _coefficient,
    'internal_damping': lambda value, name: _damping(
        cli.number(value, name, 0.0, cli.MAX_INTERNAL_DAMPING), name
    ),
    'external_damping': lambda value, name: _damping(_coefficient(value, name), name),
    'masses': lambda value, name: _entries(value, name, _mass),
    'supports': lambda value, name: _entries(value, name, _support),
    'elements': lambda value, name: cli.integer(value, name, 2, cli.MAX_ELEMENTS),
    'modes': cli.modes,
    'p_max': lambda value, name: cli.number(value, name, 0.0, cli.MAX_P_MAX, low_open=True),
    'ranges': _ranges,
}

# A worst case runs this many critical-load searches at most: the scan of the box (2 points
# per parameter and the centre, or 5 for one), a small-damping limit and a refined point per
# start; the work bound counts them all.
_WORST_CASE_SEARCHES = {count: (5 if count == 1 else 2**count + 1) + 4 for count in range(6)}


@dataclass(frozen=True)
class Case:
    """One dimensionless question: a column, how to model and search it, and the box of
    uncertain parameters whose worst case is asked for (None: none)."""

    column: Column
    settings: ModelSettings
    ranges: Mapping[str, tuple[float, float]] | None = None


def case_from(mapping: Any, names: Mapping[str, str] | None = None) -> Case:
    """The Case a mapping of ``CASE_KEYS`` describes; ValueError naming the first bad key.

    ``names`` calls keys by other names in messages (the command-line options).
    """
    names = names or {}
    if not isinstance(mapping, dict):
        raise ValueError(f'a case must be a JSON object, got {cli.shown(mapping)}')
    unknown = sorted(str(key) for key in mapping if key not in CASE_KEYS)
    if unknown:
        raise ValueError(f'unknown key {cli.shown(unknown[0])} (known: {", ".join(CASE_KEYS)})')
    values = {key: CASE_KEYS[key](value, names.get(key, key)) for key, value in mapping.items()}
    column = Column(
        values.get('kappa', 0.0),
        values.get('internal_damping', 0.0),
        values.get('external_damping', 0.0),
        values.get('masses', ()),
        values.get('supports', ()),
    )
    settings = cli.settings(values.get('elements'), values.get('modes', ''), values.get('p_max'))
    ranges = values.get('ranges')
    damped = column.damped or any(key.endswith('damping') for key in ranges or ())
    cli.check_work(
        settings,
        len(column.masses) + len(column.supports),
        damped,
        1 if ranges is None else _WORST_CASE_SEARCHES[len(ranges)],
    )
    return Case(column, settings, ranges)


# -- answers ---------------------------------------------------------------------------------


def result_to_dict(result: StabilityResult) -> dict[str, Any]:
    """The dimensionless part of the JSON answer, with the reason beside every null."""
    from beck_monitor.engine.stability import State

    answer: dict[str, Any] = {
        'critical_load': result.critical_load,
        'mode': None if result.mode is None else result.mode.value,
        # The engine gives 0 for a divergence onset; the answer has no flutter frequency.
        'frequency': result.frequency if result.mode is State.FLUTTER else None,
        'windows': [
            {'from': w.start, 'to': w.end, 'state': w.state.value} for w in result.windows
        ],
    }
    if result.critical_load is None:
        stable = f'stable up to p_max = {result.p_max:g}'
        answer.update(critical_load_reason=stable, mode_reason=stable, frequency_reason=stable)
    elif answer['frequency'] is None:
        answer['frequency_reason'] = f'the first instability is {result.mode.value}'
    return answer


def solve_case(
    column: Column, elements: int = 40, modes: int | None = 16, p_max: float = 150.0
) -> dict[str, Any]:
    """Critical load and windows of a dimensionless case as a JSON-ready dict, on the model
    the engine answers with (``assessment.answered_windows``: a damped reduced answer is
    checked against more modes, and one that comes close to an instability it does not
    reach gives way to the full model); every boundary after the first located on the full
    model."""
    return _solved(column, ModelSettings(elements, modes, p_max))[0]


def _solved(
    column: Column, settings: ModelSettings
) -> tuple[dict[str, Any], StructuralModel, StabilityResult]:
    """``solve_case``'s answer, with the model and the windows behind it."""
    from beck_monitor.engine.assessment import answered_windows, model_description

    model, result = answered_windows(column, settings, escalate=_within_work_limit(settings))
    answer = result_to_dict(result)
    answer['model'] = model_description(model)
    return answer, model, result


def _within_work_limit(settings: ModelSettings) -> FullModelMaker:
    """The answering path's escalation to the full model, refused (ValueError) where the full
    model's search is beyond the work limit."""
    from beck_monitor.engine.assessment import escalated_model

    def escalate(column: Column, elements: int, why: str) -> StructuralModel:
        try:
            cli.check_work(
                replace(settings, modes=None),
                len(column.masses) + len(column.supports),
                column.damped,
            )
        except ValueError as error:
            # The limit's own advice (fewer modes among it) does not apply to the full model.
            detail = str(error).split('; ')[0]
            raise ValueError(
                f'{why}, so the full model would answer, and {detail}; lower p_max or elements'
            ) from None
        return escalated_model(column, elements, why)

    return escalate


def answer_case(case: Case) -> dict[str, Any]:
    """The JSON answer to a dimensionless case: the windows and the sensitivities."""
    from beck_monitor.engine.sensitivity import column_sensitivities

    s = case.settings
    answer, model, result = _solved(case.column, s)
    # The sensitivities start from the same model's first boundary, found already.
    answered = (model, result)
    answer['sensitivity'] = column_sensitivities(case.column, s, answered=answered).to_dict()
    if case.ranges is not None:
        from beck_monitor.engine.robust import worst_case

        answer['robust'] = robust_to_dict(
            worst_case(case.column, {k: list(v) for k, v in case.ranges.items()}, s).to_dict(),
            s.p_max,
        )
    return answer


def robust_to_dict(robust: dict[str, Any], p_max: float) -> dict[str, Any]:
    """A worst case's JSON answer, with the reason beside its nulls."""
    from beck_monitor.engine.robust import with_reasons

    return with_reasons(robust, p_max)


def physical_assessment(
    values: Mapping[str, Any], settings: ModelSettings, *, windows: bool = True
) -> Assessment:
    """The engine's assessment of the vehicle of a parameter set, as ``query --params`` makes
    it: the answering model and every window up to p_max with ``windows``
    (``assessment.answered_windows``), else the first instability only (the same critical
    thrust, within the search's tolerance, at a fraction of the cost: ``sweep`` without
    ``--windows``). ValueError where the case needs a full model beyond the work limit."""
    from beck_monitor.engine.assessment import assess

    escalate = _within_work_limit(settings)
    return assess(vehicle_from(values), settings, windows=windows, escalate=escalate)


def answer_physical(
    values: Mapping[str, Any], settings: ModelSettings, thrust: float
) -> dict[str, Any]:
    """The JSON answer to the vehicle of a parameter set at ``thrust`` (N)."""
    from beck_monitor.engine.robust import vehicle_worst_case
    from beck_monitor.engine.sensitivity import sensitivities

    vehicle = vehicle_from(values)
    assessment = physical_assessment(values, settings)
    answer = result_to_dict(assessment.result)
    physical = assessment.to_dict(thrust)
    taken = ('critical_thrust_n', 'margin', 'state', 'flutter_frequency_hz', 'thrust_n', 'model')
    for key in taken:
        answer[key] = physical[key]
        if f'{key}_reason' in physical:
            answer[f'{key}_reason'] = physical[f'{key}_reason']
    if physical['critical_thrust_n'] is None:
        answer['margin_basis'] = 'the thrust of p_max (a lower bound)'
    answer['windows_n'] = physical['windows']
    answer['sensitivity'] = sensitivities(vehicle, settings).to_dict()
    ranges = physical_ranges_from(values)
    if not ranges.empty:
        worst = vehicle_worst_case(vehicle, ranges, settings)
        answer['robust'] = robust_to_dict(worst.to_dict(thrust), settings.p_max)
    return answer


# -- batch -----------------------------------------------------------------------------------


def _lines(handle: BinaryIO) -> Iterator[bytes | None]:
    """The lines of ``handle``; None for a line longer than ``cli.MAX_LINE`` (read past)."""
    while True:
        line = handle.readline(cli.MAX_LINE + 1)
        if not line:
            return
        if len(line) > cli.MAX_LINE and not line.endswith(b'\n'):
            while line and not line.endswith(b'\n'):
                line = handle.readline(1 << 16)
            yield None
            continue
        yield line


def answer_line(line: bytes | None, defaults: Mapping[str, Any]) -> dict[str, Any]:
    """The answer to one batch line; an error object for anything that is not a good case."""
    if line is None:
        return {'error': f'longer than {cli.MAX_LINE} characters'}
    try:
        text = line.decode('utf-8')
    except UnicodeDecodeError as error:
        return {'error': f'not UTF-8 text (byte {error.start})'}
    if not text.strip():
        return {'error': 'empty line (a case is a JSON object)'}
    try:
        case = json.loads(text, object_pairs_hook=cli.duplicate_keys)
    except json.JSONDecodeError as error:
        return {'error': f'not valid JSON: {error.msg} at column {error.colno}'}
    except RecursionError:
        return {'error': 'JSON nested too deeply'}
    except ValueError as error:
        return {'error': f'not a case: {error}'}
    try:
        if isinstance(case, dict):
            case = {**defaults, **case}
        return answer_case(case_from(case))
    except cli.ENGINE_ERRORS as error:
        return {'error': cli.engine_failure(error)}


def run_batch(handle: BinaryIO, out: TextIO, defaults: Mapping[str, Any] | None = None) -> None:
    """One strict-JSON answer line per input line, in order, whatever the line holds."""
    for number, line in enumerate(_lines(handle), start=1):
        try:
            answer = answer_line(line, defaults or {})
        except Exception as error:  # noqa: B902 - the contract is one answer for every line
            answer = {'error': cli.engine_failure(error)}
        if 'error' in answer:
            answer = {'error': f'line {number}: {answer["error"]}'}
        out.write(dumps(answer) + '\n')
        out.flush()


# -- command line ----------------------------------------------------------------------------


def _mass_argument(text: str) -> list[Any]:
    parts = text.split(':')
    if len(parts) not in (2, 3):
        raise ValueError(f'--mass takes XI:RATIO[:ROTARY], got {cli.shown(text)}')
    return [cli.literal(part) for part in parts]


def _support_argument(text: str) -> list[Any]:
    parts = text.split(':')
    if len(parts) != 2:
        raise ValueError(f'--support takes XI:STIFFNESS or XI:rigid, got {cli.shown(text)}')
    return [cli.literal(part) for part in parts]


def _range_argument(text: str) -> list[Any]:
    parts = text.split(':')
    if len(parts) != 2:
        raise ValueError(f'a range takes LO:HI, got {cli.shown(text)}')
    return [cli.literal(part) for part in parts]


def _text_argument(check: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            return check(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    return parse


# Options that are case keys: (flag, key, argparse type, help). Given on the command line they
# make the case (or every batch line's defaults); the same checker reads them either way.
CASE_OPTIONS: tuple[tuple[str, str, str], ...] = (
    ('--kappa', 'kappa', 'foundation stiffness k L^4 / EI (default 0)'),
    ('--internal-damping', 'internal_damping', 'Kelvin-Voigt damping gamma (default 0)'),
    ('--external-damping', 'external_damping', 'viscous damping c L^2 / sqrt(m EI) (default 0)'),
    ('--elements', 'elements', f'finite elements, 2 to {cli.MAX_ELEMENTS} (default 40)'),
    (
        '--modes',
        'modes',
        f"modes of the reduced model, 1 to {cli.MAX_MODES}; 0 or 'full': the full model "
        '(default 16)',
    ),
    (
        '--p-max',
        'p_max',
        f'largest dimensionless load searched, up to {cli.MAX_P_MAX:g} (default 150)',
    ),
)
FLAGS = {key: flag for flag, key, _ in CASE_OPTIONS}
FLAGS.update(masses='--mass', supports='--support', ranges=FLAG_OF_RANGES)
# Options of the physical case only, refused without --params and with --batch.
PHYSICAL_OPTIONS = ('thrust', 'payload_mass', 'payload_position', 'set')
# The parameters ``--set`` changes: those that make the vehicle, its uncertainty box and its
# model (the others are the node's own: its topics, timing and identification).
SET_GROUPS = ('vehicle.', 'payload.', 'support.', 'uncertainty.', 'model.')
# Case options that describe a dimensionless column, refused with --params (the file does).
COLUMN_KEYS = ('kappa', 'internal_damping', 'external_damping', 'masses', 'supports', 'ranges')


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(
        prog='query', description="Critical load and stability windows of Beck's column."
    )
    for flag, key, text in CASE_OPTIONS:
        parser.add_argument(flag, dest=key, type=cli.literal, default=None, help=text)
    parser.add_argument(
        '--mass',
        dest='masses',
        type=_text_argument(_mass_argument),
        action='append',
        default=None,
        metavar='XI:RATIO[:ROTARY]',
        help=f'point mass M/(mL), rotary J/(mL^3); up to {cli.MAX_ATTACHMENTS}',
    )
    parser.add_argument(
        '--support',
        dest='supports',
        type=_text_argument(_support_argument),
        action='append',
        default=None,
        metavar='XI:STIFFNESS',
        help=f"support k_s L^3 / EI, or 'rigid'; up to {cli.MAX_ATTACHMENTS}",
    )
    for key in RANGE_LIMITS:
        parser.add_argument(
            f'--{key.replace("_", "-")}-range',
            dest=f'range_{key}',
            type=_text_argument(_range_argument),
            default=None,
            metavar='LO:HI',
            help=f'uncertain {key.replace("_", " ")}: the '
            'worst case over it (with the other ranges)',
        )
    parser.add_argument(
        '--params', metavar='FILE', help="the node's YAML parameter file: physical case"
    )
    parser.add_argument('--thrust', default=None, help='thrust, N (physical case; default 0)')
    parser.add_argument('--payload-mass', default=None, help='payload mass, kg (physical case)')
    parser.add_argument(
        '--payload-position',
        default=None,
        help='payload position from the clamped end, m (physical case)',
    )
    parser.add_argument(
        '--set',
        action='append',
        default=None,
        metavar='NAME=VALUE',
        help='a parameter of the file changed for this query, named as in the parameter '
        'table (physical case; repeatable): --set support.stiffness=100000.0',
    )
    parser.add_argument(
        '--batch',
        metavar='FILE',
        help="JSON lines of dimensionless cases ('-' for standard input); the "
        "case options above are every line's defaults",
    )
    parser.add_argument(
        '--json',
        action='store_true',
        help='print one JSON object (a batch always prints JSON lines)',
    )
    return parser


def _given_case(args: argparse.Namespace) -> dict[str, Any]:
    """The case keys given on the command line, as a batch line would hold them."""
    given = {
        key: getattr(args, key) for _, key, _ in CASE_OPTIONS if getattr(args, key) is not None
    }
    for key in ('masses', 'supports'):
        if getattr(args, key) is not None:
            given[key] = getattr(args, key)
    ranges = {
        key: getattr(args, f'range_{key}')
        for key in RANGE_LIMITS
        if getattr(args, f'range_{key}') is not None
    }
    if ranges:
        given['ranges'] = ranges
    return given


def _setting(text: str) -> tuple[str, Any]:
    """The parameter and value of a ``--set NAME=VALUE``, checked as the node checks it (an
    integer for a double is the double; true or false for a boolean)."""
    name, equals, word = (part.strip() for part in text.partition('='))
    if not equals or not name:
        raise ValueError(f'--set must be NAME=VALUE, got {cli.shown(text)}')
    spec = SPECS.get(name)
    if spec is None or not name.startswith(SET_GROUPS) or spec.items is not None:
        known = sorted(n for n, s in SPECS.items() if n.startswith(SET_GROUPS) and s.items is None)
        raise ValueError(
            f'--set: {name!r} is not a parameter a query changes (known: {", ".join(known)})'
        )
    value: Any = cli.literal(word)
    if spec.kind is bool:
        value = {'true': True, 'false': False}.get(word.lower(), word)
    try:
        return name, spec.check(spec.as_declared(value))
    except ValueError as error:
        raise ValueError(f'--set: {error}') from None


def _physical(args: argparse.Namespace, given: Mapping[str, Any]) -> dict[str, Any]:
    if 'ranges' in given:
        raise ValueError(
            'the --*-range options are dimensionless; with --params the '
            "file's uncertainty.* parameters give the box"
        )
    refused = [key for key in COLUMN_KEYS if key in given]
    if refused:
        raise ValueError(
            f'{FLAGS[refused[0]]} describes a dimensionless column; with '
            '--params the file describes the vehicle'
        )
    values = load_params_file(args.params)
    if args.payload_mass is not None:
        values['payload.mass'] = cli.number(
            cli.literal(args.payload_mass), '--payload-mass', 0.0, SPECS['payload.mass'].high
        )
    if args.payload_position is not None:
        values['payload.position'] = cli.number(
            cli.literal(args.payload_position), '--payload-position', 0.0
        )
    if args.set:
        # The payload options set the same parameters: --payload-mass is payload.mass.
        options = {'payload.mass': args.payload_mass, 'payload.position': args.payload_position}
        changed: dict[str, Any] = {}
        for text in args.set:
            name, value = _setting(text)
            if name in changed or options.get(name) is not None:
                # As any option given twice: the value taken would be a guess.
                other = '--set' if name in changed else '--' + name.replace('.', '-')
                raise ValueError(f'--set: {name} given twice ({other} and --set)')
            changed[name] = value
        try:
            values = validate({**values, **changed}, accelerometers=False)
        except ValueError as error:
            raise ValueError(f'--set: {error}') from None
        for name in changed:
            # As a sweep refuses them: an answer that cannot move would look like one that
            # did not need to.
            why = inert(name, values, ())
            if why:
                raise ValueError(f'--set: {name} has no effect here: {why}')
    thrust = (
        0.0
        if args.thrust is None
        else cli.number(cli.literal(args.thrust), '--thrust', -cli.MAX_THRUST, cli.MAX_THRUST)
    )
    vehicle_from(values)
    model = {
        key: CASE_KEYS[key](given[key], FLAGS[key])
        for key in ('elements', 'modes', 'p_max')
        if key in given
    }
    settings = cli.settings(
        model.get('elements'),
        model.get('modes', ''),
        model.get('p_max'),
        model_settings_from(values),
    )
    column = vehicle_from(values).column()
    cli.check_column(column, f'the vehicle of {args.params}')
    uncertain = [
        key
        for key in values
        if key.startswith('uncertainty.')
        and key.endswith('_min')
        and values[key] < values[key[:-4] + '_max']
    ]
    damped = column.damped or any('damping' in key for key in uncertain)
    cli.check_work(
        settings,
        len(column.masses) + len(column.supports),
        damped,
        _WORST_CASE_SEARCHES[len(uncertain)] if uncertain else 1,
    )
    return answer_physical(values, settings, thrust)


def _print_text(answer: dict[str, Any], out: TextIO) -> None:
    def g(value: float) -> str:
        return significant(value, 6)

    if answer['critical_load'] is None:
        out.write(f'stable up to p = {g(answer["windows"][-1]["to"])}\n')
    else:
        line = f'critical load p = {significant(answer["critical_load"], 5)} ({answer["mode"]}'
        if answer['mode'] == 'flutter':
            line += f', Omega = {significant(answer["frequency"], 5)}'
        out.write(line + ')\n')
    if 'critical_thrust_n' in answer:
        thrust = answer['critical_thrust_n']
        out.write('critical thrust ' + ('none' if thrust is None else f'{g(thrust)} N'))
        if answer['flutter_frequency_hz'] is not None:
            out.write(f', flutter at {significant(answer["flutter_frequency_hz"], 4)} Hz')
        state = answer['state']
        if 'state_reason' in answer:
            state += f' ({answer["state_reason"]}: raise --p-max)'
        out.write(
            f'\nat {g(answer["thrust_n"])} N: {state}, margin {significant(answer["margin"], 4)}\n'
        )
    robust = answer.get('robust')
    if robust is not None:
        if robust['critical_load'] is None:
            out.write('worst case: stable up to p_max over the whole box\n')
        else:
            line = f'worst case p = {significant(robust["critical_load"], 5)} ({robust["mode"]}'
            if robust.get('critical_thrust_n') is not None:
                line += f', {g(robust["critical_thrust_n"])} N'
            where = robust['limit'] or ', '.join(
                f'{key} = {significant(value, 4)}' for key, value in robust['at'].items()
            )
            line += f'; {where})'
            if robust.get('margin') is not None:
                line += f', margin {significant(robust["margin"], 4)}'
            out.write(line + '\n')
    hint = answer.get('sensitivity', {}).get('hint')
    if hint:
        out.write(f'sensitivity: {hint}\n')
    out.write('windows:\n')
    key_from, key_to = ('from_n', 'to_n') if 'critical_thrust_n' in answer else ('from', 'to')
    for w in answer.get('windows_n', answer['windows']):
        out.write(f'  {g(w[key_from]):>12} .. {g(w[key_to]):>12}  {w["state"]}\n')


@cli.quiet_on_broken_pipe
def main(argv: list[str] | None = None) -> int:
    # The engine's matrices are small: BLAS threads only add their start-up and, on a busy
    # machine, their waits (a full model's build took 33 ms on two threads, 2.5 ms on one).
    # Set before numpy loads, which is after the arguments are checked; a user's own setting
    # stands.
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    parser = build_parser()
    args = parser.parse_args(argv)
    given = _given_case(args)
    if args.batch is not None:
        refused = [
            name for name in ('params', *PHYSICAL_OPTIONS) if getattr(args, name) is not None
        ]
        if refused:
            parser.error(
                f'--{refused[0].replace("_", "-")} is for one physical case; batch '
                'lines are dimensionless cases'
            )
        try:
            # Checked once here, so that a bad default is refused before the first line.
            case_from(given, FLAGS)
        except ValueError as error:
            parser.error(str(error))
        try:
            handle = sys.stdin.buffer if args.batch == '-' else open(args.batch, 'rb')
        except OSError as error:
            parser.error(f'cannot read --batch {args.batch}: {error.strerror}')
        with handle:
            run_batch(handle, sys.stdout, given)
        return 0
    try:
        answer = _answer(args, given)
    except cli.ENGINE_ERRORS as error:
        parser.error(cli.engine_failure(error))
    if args.json:
        sys.stdout.write(dumps(answer) + '\n')
    else:
        _print_text(answer, sys.stdout)
    return 0


def _answer(args: argparse.Namespace, given: Mapping[str, Any]) -> dict[str, Any]:
    if args.params is not None:
        return _physical(args, given)
    refused = [name for name in PHYSICAL_OPTIONS if getattr(args, name) is not None]
    if refused:
        raise ValueError(f'--{refused[0].replace("_", "-")} needs --params FILE')
    return answer_case(case_from(given, FLAGS))


if __name__ == '__main__':
    sys.exit(main())
