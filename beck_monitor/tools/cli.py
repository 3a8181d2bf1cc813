"""Arguments, limits and refusals shared by the command-line tools (``query``, ``stability_map``).

Every bad or oversized input is refused before any computation, with exit status 2 and one
line naming the problem; this module and what it imports stay free of numpy and scipy, and the
tools import the engine only once the arguments are checked, so a refusal is immediate. The
limits keep the largest allowed case to seconds and a few hundred MiB on a small machine
(README, "Limits of the tools"); they are the same for a command-line option and for the batch
key that means the same thing.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import functools
import math
import os
from pathlib import Path
import re
import sys
from typing import Any

from beck_monitor.engine.column import (  # noqa: F401  (the tools' limits, re-exported)
    check_column,
    MAX_COEFFICIENT,
    MAX_INTERNAL_DAMPING,
    MAX_SUPPORT_STIFFNESS,
)
from beck_monitor.engine.quantities import MAX_THRUST_N
from beck_monitor.engine.settings import (
    DEFAULT_ELEMENTS,
    DEFAULT_MODES,
    DEFAULT_P_MAX,
    ModelSettings,
)


def quiet_on_broken_pipe(main: Callable[..., int]) -> Callable[..., int]:
    """A command whose reader goes away (``query ... | head -1``) stops without a traceback,
    with exit code 1 as Python gives for it: the rest of its output has no reader."""

    @functools.wraps(main)
    def run(argv: Sequence[str] | None = None) -> int:
        try:
            return main(argv)
        except BrokenPipeError:
            # Python flushes stdout once more on the way out: let that flush go nowhere.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 1

    return run


MAX_ELEMENTS = 100
MAX_MODES = 48
MAX_P_MAX = 1000.0
# Point masses and supports of one case: each adds a node to the full model and a static
# shape to the reduced one.
MAX_ATTACHMENTS = 8
MAX_THRUST = MAX_THRUST_N  # N, shared with the node
# Maps: positions, curves (values), chart rows, engine runs and picture pixels.
MAX_POSITIONS = 400
MAX_VALUES = 10
MAX_LOADS = 2000
MAX_MAP_POINTS = 2000
MAX_PIXELS = (4000, 4000)
MIN_PIXELS = (200, 150)
# Damping values of the paradox picture and internal-damping samples per curve.
MAX_GAMMA_COUNT = 200
# Work of one window search: p_max x n^3, n the size of the eigenproblem solved at each load
# (the model's degrees of freedom, twice that with damping). Its largest allowed cases (a
# damped reduced model of 48 modes to p_max = 450, a damped full model of 40 elements to
# p_max = 32, an undamped one of 100 elements to 50) take about the same time.
MAX_WORK = 4e8
# The same for all the engine runs of one map together.
MAX_MAP_WORK = 8e8
# One batch line, characters: far more than any case within the limits needs.
MAX_LINE = 100_000

# What the engine can raise on a case that passed the checks (an ill-conditioned eigenproblem:
# numpy's LinAlgError is a ValueError; a matrix too large for memory): the tools report it as
# one line, never a traceback.
ENGINE_ERRORS = (ValueError, ArithmeticError, MemoryError)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors and negative numbers as option values.

    ``--thrust -1e5`` is read as ``--thrust=-1e5``: argparse alone takes ``-1e5`` for an
    option, since only plain integers and decimals look like negative numbers to it.
    """

    def error(self, message: str) -> None:
        # One line naming the problem, status 2, as argparse does, without the usage block;
        # an argument's own line breaks (argparse quotes unrecognised ones as they are) shown
        # escaped, so the message stays one line.
        message = ' '.join(message.replace('\r', '\\r').replace('\n', '\\n').split())
        self.exit(2, f'{self.prog}: error: {message}\n')

    def parse_args(
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> argparse.Namespace:
        argv = self._join_negative_values(list(sys.argv[1:] if args is None else args))
        self._refuse_repeats(argv)
        return super().parse_args(argv, namespace)

    def _refuse_repeats(self, argv: list[str]) -> None:
        # argparse keeps the last of an option given twice; a second --params or --thrust is
        # far more often a slip than a wish, and the first would be dropped without a word.
        single = {
            option: action
            for action in self._actions
            if isinstance(action, (argparse._StoreAction, argparse._StoreTrueAction))
            for option in action.option_strings
        }
        seen: dict[argparse.Action, str] = {}
        for i, token in enumerate(argv):
            if token == '--':
                break
            option, _, value = token.partition('=') if token.startswith('--') else (token, '', '')
            action = single.get(option)
            if action is None:
                continue
            if not value and action.nargs != 0 and i + 1 < len(argv):
                value = argv[i + 1]
            given = repr(value) if value else option
            if action in seen:
                self.error(f'{option} given twice ({seen[action]}, then {given}): give it once')
            seen[action] = given

    def _join_negative_values(self, argv: list[str]) -> list[str]:
        takes_one = {
            option
            for action in self._actions
            if action.nargs is None and action.option_strings
            for option in action.option_strings
        }
        out: list[str] = []
        i = 0
        while i < len(argv):
            token = argv[i]
            if (
                token in takes_one
                and i + 1 < len(argv)
                and argv[i + 1].startswith('-')
                and _is_number(argv[i + 1])
            ):
                out.append(f'{token}={argv[i + 1]}')
                i += 2
                continue
            out.append(token)
            i += 1
        return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# -- study files: YAML as a reader of it expects ----------------------------------------------

# YAML 1.2's floats that YAML 1.1 (PyYAML's) reads as text: an exponent without its sign, or a
# mantissa without a point ('1.0e4', '2e5'). A study file's SI values are written so; the
# parameter file (``core.params``) already reads them as ROS does, as doubles.
_UNSIGNED_EXPONENT = re.compile(r'^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$')


def duplicate_keys(pairs: list[tuple[Any, Any]]) -> dict[Any, Any]:
    """A JSON object's pairs as a dict (``json.loads``' ``object_pairs_hook``); ValueError on
    a key given twice, which would otherwise keep its last value unseen."""
    out: dict[Any, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f'key {key!r} given twice')
        out[key] = value
    return out


def read_yaml(path: str | Path, where: str) -> Any:
    """The YAML document of a study file (``--ranges``, ``--distributions``), with YAML 1.2's
    floats (``1.0e4``) and a key given twice refused; ValueError naming ``where`` and the
    line otherwise (unreadable, not UTF-8, not YAML, nested too deeply)."""
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    if key in seen:
                        line = key_node.start_mark.line + 1
                        raise ValueError(f'{where}: key {key!r} given twice (line {line})')
                    seen.add(key)
                except TypeError:
                    pass  # unhashable: the mapping's own construction refuses it
            return super().construct_mapping(node, deep)

    Loader.add_implicit_resolver(
        'tag:yaml.org,2002:float', _UNSIGNED_EXPONENT, list('-+.0123456789')
    )
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as error:
        raise ValueError(f'cannot read {where}: {error.strerror}') from None
    except UnicodeDecodeError as error:
        raise ValueError(f'{where} is not UTF-8 text (byte {error.start})') from None
    try:
        return yaml.load(text, Loader=Loader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        raise ValueError(f'{where} is not valid YAML{at}') from None
    except RecursionError:
        raise ValueError(f'{where} is nested too deeply') from None


# -- values: one check for a command-line text and for a JSON value -------------------------


def literal(text: str) -> Any:
    """A command-line text as the JSON value it spells: an int, a float, or the text itself."""
    stripped = text.strip()
    if stripped.lstrip('+-').isdigit() and len(stripped) <= 30:
        return int(stripped)
    try:
        return float(stripped)
    except ValueError:
        return text


def number(
    value: Any,
    name: str,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
) -> float:
    """``value`` (a JSON number) as a finite float in [low, high]; ValueError naming it.

    Booleans and strings are not numbers. ``low_open`` excludes ``low`` itself.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {shown(value)}')
    try:
        parsed = float(value)
    except OverflowError:
        raise ValueError(
            f'{name} must be <= {high:g}, got an integer of {len(str(abs(value)))} digits'
        ) from None
    if not math.isfinite(parsed):
        raise ValueError(f'{name} must be finite, got {shown(value)}')
    if parsed < low or (low_open and parsed == low):
        relation = '>' if low_open else '>='
        raise ValueError(f'{name} must be {relation} {low:g}, got {shown(value)}')
    if parsed > high:
        raise ValueError(f'{name} must be <= {high:g}, got {shown(value)}')
    return parsed


def integer(value: Any, name: str, low: int, high: int) -> int:
    """``value`` (a JSON integer) as an int in [low, high]; ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f'{name} must be an integer from {low} to {high}, got {shown(value)}')
    return value


def modes(value: Any, name: str = 'modes') -> int | None:
    """A mode count of the reduced model, or None for the full model ('full' or 0)."""
    if value == 'full':
        return None
    try:
        count = integer(value, name, 0, MAX_MODES)
    except ValueError:
        raise ValueError(
            f'{name} must be an integer from 1 to {MAX_MODES}, or 0 or '
            f"'full' for the full model, got {shown(value)}"
        ) from None
    # 0 is the parameter table's full model (model.modes), so a value copied from the node's
    # YAML means the same here.
    return count or None


def settings(
    elements: int | None,
    mode_count: int | None | str,
    p_max: float | None,
    base: ModelSettings | None = None,
) -> ModelSettings:
    """ModelSettings from checked values (None: ``base``'s, or the engine's defaults).

    ``mode_count`` is an int, None for the full model, or '' for the default.
    """
    base = base or ModelSettings(DEFAULT_ELEMENTS, DEFAULT_MODES, DEFAULT_P_MAX)
    chosen = ModelSettings(
        base.elements if elements is None else elements,
        base.modes if mode_count == '' else mode_count,
        base.p_max if p_max is None else p_max,
    )
    if chosen.elements > MAX_ELEMENTS:
        raise ValueError(f'elements must be <= {MAX_ELEMENTS}, got {chosen.elements}')
    if chosen.p_max > MAX_P_MAX:
        raise ValueError(f'p_max must be <= {MAX_P_MAX:g}, got {chosen.p_max:g}')
    if chosen.modes is not None and chosen.modes > min(MAX_MODES, 2 * chosen.elements):
        raise ValueError(
            f'modes must be <= {min(MAX_MODES, 2 * chosen.elements)} with '
            f'{chosen.elements} elements (2 * elements degrees of freedom, at '
            f'most {MAX_MODES}), got {chosen.modes}'
        )
    return chosen


def check_work(
    chosen: ModelSettings,
    attachments: int,
    damped: bool,
    runs: int = 1,
    *,
    first_only: bool = False,
) -> None:
    """Refuse a case (or ``runs`` of them, a map) beyond ``MAX_WORK`` (``MAX_MAP_WORK``).

    ``first_only``: the runs search the first instability only, which samples the load half
    as densely and stops there, so it counts half. Raises ValueError naming the size of the
    problem and what would make it smaller.
    """
    if chosen.modes is None:
        # Hermite elements: two degrees of freedom per node, a node added at each attachment.
        size = 2 * (chosen.elements + attachments)
        model = f'full model of {chosen.elements} elements'
    else:
        size = chosen.modes
        model = f'reduced model of {chosen.modes} modes'
    n = 2 * size if damped else size
    work = runs * chosen.p_max * n**3 * (0.5 if first_only else 1.0)
    if damped and chosen.modes is None:
        # The damped full model's search refines several times more than the others of the
        # same p_max x n^3 (README, Limits), so it counts three times.
        work *= 3.0
    limit = MAX_WORK if runs == 1 else MAX_MAP_WORK
    if work > limit:
        times = '' if runs == 1 else f'{runs} runs x '
        weights = (' / 2' if first_only else '') + (
            ' x 3' if damped and chosen.modes is None else ''
        )
        raise ValueError(
            f'case too large: {times}p_max x n^3{weights} = {work:.3g} > {limit:.3g} ({model}, '
            f'{"damped, " if damped else ""}n = {n}); lower p_max or elements, use fewer '
            f'modes{"" if runs == 1 else " or fewer positions"}'
        )


def shown(value: Any) -> str:
    """``repr(value)`` cut to a readable length (an oversized input stays one short line)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + '...'


def argument(check: Callable[[Any], Any]) -> Callable[[str], Any]:
    """An argparse ``type``: ``check`` of the text's literal value; ValueError refuses it."""

    def parse(text: str) -> Any:
        try:
            return check(literal(text))
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    return parse


# -- output files ----------------------------------------------------------------------------


def check_output(text: str, suffix: str, option: str = '--output') -> Path:
    """The output path ``text`` if a file with ``suffix`` can be written there; else ValueError.

    Checked before any computation: an empty name, a directory, a missing or read-only
    directory, or a file that cannot be replaced.
    """
    if not text or not text.strip():
        raise ValueError(f'{option} must name a {suffix} file, got an empty name')
    path = Path(text)
    if path.suffix.lower() != suffix:
        raise ValueError(f'{option} must name a {suffix} file, got {text!r}')
    directory = path.parent
    if directory.exists() and not directory.is_dir():
        raise ValueError(f'{option} directory {str(directory)!r} is a file')
    if not directory.is_dir():
        raise ValueError(f'{option} directory {str(directory)!r} does not exist')
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f'{option} directory {str(directory)!r} is not writable')
    for target in (path, path.with_suffix('.csv')):
        if target.is_dir():
            raise ValueError(f'{option} {str(target)!r} is a directory')
        if target.exists() and not os.access(target, os.W_OK):
            raise ValueError(f'{option} {str(target)!r} exists and is not writable')
    return path


def engine_failure(error: BaseException) -> str:
    """One line for an error the engine raised on a case that passed the checks."""
    if isinstance(error, MemoryError):
        return 'the case needs more memory than this machine has'
    if isinstance(error, ValueError):
        return str(error)
    return f'the engine could not solve this case ({type(error).__name__}: {error})'
