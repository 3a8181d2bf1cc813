"""Command-line critical-load queries: ``query`` or ``python -m beck_monitor.query``.

Dimensionless case::

    query --kappa 10 --mass 0.5:0.3 --support 0.8:rigid --json

Physical case, from the node's parameter file::

    query --params config/monitor.yaml --thrust 2.0e5 --payload-position 4.0 --json

Batch of dimensionless cases, one JSON object a line in and out::

    query --batch cases.jsonl
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Sequence

from beck_monitor.assessment import assess
from beck_monitor.column import Column, PointMass, Support
from beck_monitor.model import build_model
from beck_monitor.params import load_params_file, model_settings_from, vehicle_from
from beck_monitor.sensitivity import column_sensitivities, sensitivities
from beck_monitor.settings import ModelSettings
from beck_monitor.stability import StabilityResult, stability_windows


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        # One line naming the problem, status 2, as argparse does, without the usage block.
        self.exit(2, f'{self.prog}: error: {message}\n')


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{what} {text!r} is not a number') from None
    return value


def _mass(text: str) -> PointMass:
    parts = text.split(':')
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f'--mass takes XI:RATIO[:ROTARY], got {text!r}')
    values = [_number(part, 'mass field') for part in parts]
    try:
        return PointMass(*values)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f'--mass {text}: {error}') from None


def _support(text: str) -> Support:
    parts = text.split(':')
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f'--support takes XI:STIFFNESS or XI:rigid, got {text!r}')
    xi = _number(parts[0], 'support position')
    stiffness: float | str = parts[1] if parts[1].strip().lower() == 'rigid' else _number(
        parts[1], 'support stiffness')
    try:
        return Support(xi, stiffness)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f'--support {text}: {error}') from None


def _modes(text: str) -> int | str:
    if text == 'full':
        return 'full'
    message = f"--modes takes a positive integer or 'full', got {text!r}"
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(message) from None
    if value < 1:
        raise argparse.ArgumentTypeError(message)
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--elements takes an integer >= 2, got {text!r}')
    if value < 2:
        raise argparse.ArgumentTypeError(f'--elements takes an integer >= 2, got {text!r}')
    return value


def _finite(what: str):
    def parse(text: str) -> float:
        value = _number(text, what)
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'{what} must be finite, got {text!r}')
        return value
    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog='query', description="Critical load and stability windows of Beck's column.")
    parser.add_argument('--kappa', type=_finite('--kappa'), default=0.0,
                        help='foundation stiffness k L^4 / EI (default 0)')
    parser.add_argument('--internal-damping', type=_finite('--internal-damping'), default=0.0,
                        help='Kelvin-Voigt damping gamma (default 0)')
    parser.add_argument('--external-damping', type=_finite('--external-damping'), default=0.0,
                        help='viscous damping c L^2 / sqrt(m EI) (default 0)')
    parser.add_argument('--mass', type=_mass, action='append', default=[],
                        metavar='XI:RATIO[:ROTARY]', help='point mass M/(mL), rotary J/(mL^3)')
    parser.add_argument('--support', type=_support, action='append', default=[],
                        metavar='XI:STIFFNESS', help="support k_s L^3 / EI, or 'rigid'")
    parser.add_argument('--elements', type=_positive_int, default=None,
                        help='finite elements (default 40)')
    parser.add_argument('--modes', type=_modes, default=None, metavar='R|full',
                        help="modes of the reduced model, or 'full' (default 16)")
    parser.add_argument('--p-max', type=_finite('--p-max'), default=None,
                        help='largest dimensionless load searched (default 150)')
    parser.add_argument('--params', metavar='FILE',
                        help="the node's YAML parameter file: physical case")
    parser.add_argument('--thrust', type=_finite('--thrust'), default=0.0,
                        help='thrust, N (physical case)')
    parser.add_argument('--payload-mass', type=_finite('--payload-mass'), default=None,
                        help='payload mass, kg (physical case)')
    parser.add_argument('--payload-position', type=_finite('--payload-position'), default=None,
                        help='payload position from the clamped end, m (physical case)')
    parser.add_argument('--batch', metavar='FILE',
                        help="JSON lines of dimensionless cases ('-' for standard input)")
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    return parser


def result_to_dict(result: StabilityResult) -> dict[str, Any]:
    """The dimensionless part of the JSON answer."""
    return {
        'critical_load': result.critical_load,
        'mode': None if result.mode is None else result.mode.value,
        'frequency': result.frequency,
        'windows': [{'from': w.start, 'to': w.end, 'state': w.state.value}
                    for w in result.windows],
    }


def solve_case(column: Column, elements: int = 40, modes: int | None = 16,
               p_max: float = 150.0) -> dict[str, Any]:
    """Critical load and windows of a dimensionless case as a JSON-ready dict."""
    model = build_model(column, elements, modes)
    return result_to_dict(stability_windows(model, p_max))


def _case_from_json(case: Any) -> tuple[Column, int, int | None, float]:
    if not isinstance(case, dict):
        raise ValueError('a case must be a JSON object')
    known = {'kappa', 'internal_damping', 'external_damping', 'masses', 'supports', 'p_max',
             'elements', 'modes'}
    unknown = sorted(set(case) - known)
    if unknown:
        raise ValueError(f'unknown key {unknown[0]!r}')
    masses = []
    for entry in case.get('masses', []):
        if not isinstance(entry, list) or len(entry) not in (2, 3):
            raise ValueError(f'masses entries are [xi, ratio, rotary?], got {entry!r}')
        masses.append(PointMass(*entry))
    supports = []
    for entry in case.get('supports', []):
        if not isinstance(entry, list) or len(entry) != 2:
            raise ValueError(f'supports entries are [xi, stiffness or "rigid"], got {entry!r}')
        supports.append(Support(*entry))
    column = Column(case.get('kappa', 0.0), case.get('internal_damping', 0.0),
                    case.get('external_damping', 0.0), tuple(masses), tuple(supports))
    elements = case.get('elements', 40)
    if isinstance(elements, bool) or not isinstance(elements, int) or elements < 2:
        raise ValueError(f'elements must be an integer >= 2, got {elements!r}')
    modes = case.get('modes', 16)
    if modes == 'full':
        modes = None
    elif isinstance(modes, bool) or not isinstance(modes, int) or modes < 1:
        raise ValueError(f"modes must be a positive integer or 'full', got {modes!r}")
    p_max = case.get('p_max', 150.0)
    if isinstance(p_max, bool) or not isinstance(p_max, (int, float)) or not (
            math.isfinite(p_max) and p_max > 0):
        raise ValueError(f'p_max must be a finite number > 0, got {p_max!r}')
    return column, elements, modes, float(p_max)


def run_batch(lines: Sequence[str], out) -> None:
    """One JSON result line per input line, in order; a bad line gives an error object."""
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            answer = solve_case(*_case_from_json(json.loads(line)))
        except json.JSONDecodeError as error:
            answer = {'error': f'line {number}: not valid JSON: {error.msg}'}
        except (ValueError, TypeError) as error:
            answer = {'error': f'line {number}: {error}'}
        out.write(json.dumps(answer) + '\n')
        out.flush()


def _print_text(answer: dict[str, Any], out) -> None:
    if answer['critical_load'] is None:
        out.write(f"stable up to p = {answer['windows'][-1]['to']:g}\n")
    else:
        line = f"critical load p = {answer['critical_load']:.5g} ({answer['mode']}"
        if answer['mode'] == 'flutter':
            line += f", Omega = {answer['frequency']:.5g}"
        out.write(line + ')\n')
    if 'critical_thrust_n' in answer:
        thrust = answer['critical_thrust_n']
        out.write('critical thrust ' + ('none' if thrust is None else f'{thrust:.6g} N'))
        if answer['flutter_frequency_hz'] is not None:
            out.write(f", flutter at {answer['flutter_frequency_hz']:.4g} Hz")
        out.write(f"\nat {answer['thrust_n']:g} N: {answer['state']}, "
                  f"margin {answer['margin']:.4f}\n")
    hint = answer.get('sensitivity', {}).get('hint')
    if hint:
        out.write(f'sensitivity: {hint}\n')
    out.write('windows:\n')
    key_from, key_to = ('from_n', 'to_n') if 'critical_thrust_n' in answer else ('from', 'to')
    for w in answer.get('windows_n', answer['windows']):
        out.write(f"  {w[key_from]:12.6g} .. {w[key_to]:12.6g}  {w['state']}\n")


def _chosen_modes(modes: int | str) -> int | None:
    return None if modes == 'full' else modes


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.batch is not None:
        try:
            handle = sys.stdin if args.batch == '-' else open(args.batch)
        except OSError as error:
            parser.error(f'cannot read --batch {args.batch}: {error.strerror}')
        with handle:
            run_batch(handle.readlines(), sys.stdout)
        return 0
    if args.params is not None:
        try:
            values = load_params_file(args.params)
            if args.payload_mass is not None:
                values['payload.mass'] = args.payload_mass
            if args.payload_position is not None:
                values['payload.position'] = args.payload_position
            vehicle = vehicle_from(values)
        except ValueError as error:
            parser.error(str(error))
        if args.p_max is not None and args.p_max <= 0:
            parser.error(f'--p-max must be > 0, got {args.p_max!r}')
        base = model_settings_from(values)
        settings = ModelSettings(
            args.elements or base.elements,
            base.modes if args.modes is None else _chosen_modes(args.modes),
            args.p_max or base.p_max)
        assessment = assess(vehicle, settings)
        answer = result_to_dict(assessment.result)
        physical = assessment.to_dict(args.thrust)
        answer.update({key: physical[key] for key in (
            'critical_thrust_n', 'margin', 'state', 'flutter_frequency_hz', 'thrust_n')})
        answer['windows_n'] = physical['windows']
        answer['sensitivity'] = sensitivities(vehicle, settings).to_dict()
    else:
        if args.payload_mass is not None or args.payload_position is not None:
            parser.error('--payload-mass and --payload-position need --params FILE')
        try:
            column = Column(args.kappa, args.internal_damping, args.external_damping,
                            tuple(args.mass), tuple(args.support))
            p_max = 150.0 if args.p_max is None else args.p_max
            if p_max <= 0:
                raise ValueError(f'--p-max must be > 0, got {p_max!r}')
            settings = ModelSettings(
                args.elements or 40, 16 if args.modes is None else _chosen_modes(args.modes),
                p_max)
            answer = solve_case(column, settings.elements, settings.modes, settings.p_max)
            answer['sensitivity'] = column_sensitivities(column, settings).to_dict()
        except ValueError as error:
            parser.error(str(error))
    if args.json:
        sys.stdout.write(json.dumps(answer) + '\n')
    else:
        _print_text(answer, sys.stdout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
