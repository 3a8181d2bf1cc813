"""The monitor's parameters: one table shared by the node, its YAML file and the query tool.

Names, units, ranges and defaults live here once. The node declares ROS parameters from
``PARAMETERS``; ``query --params FILE`` reads the same YAML file (shaped
``/**: ros__parameters: ...``) without ROS. The ranges of the worst case over uncertain
parameters (``uncertainty.*``) are made from the engine's default box (``ranges.UNCERTAIN``):
settings flow from the engine into this table, never back.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import re
import sys
from typing import Any

from beck_monitor.engine.ranges import (
    check_physical_ranges,
    PHYSICAL,
    PhysicalRanges,
    RangeError,
    UNCERTAIN,
)
from beck_monitor.engine.settings import (
    DEFAULT_ELEMENTS,
    DEFAULT_MODES,
    DEFAULT_P_MAX,
    ModelSettings,
)
from beck_monitor.engine.vehicle import FieldError, Vehicle

# ModelSettings is re-exported: a parameter set maps onto it (model_settings_from).
__all__ = [
    'ModelSettings',
    'PARAMETERS',
    'ParameterSpec',
    'SPECS',
    'DEFAULTS',
    'validate',
    'vehicle_from',
    'model_settings_from',
    'physical_ranges_from',
    'checked_ranges',
    'load_params_file',
]

NODE_NAME = 'beck_monitor'


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: dotted ROS name, default (its type is the parameter's type), unit, range.

    An array parameter has a tuple default and ``items``, the type of its elements (``str``
    or ``float``); ``low`` and ``high`` then bound each element. ``read_only`` parameters are
    set when the node starts (what it subscribes to) and refused at runtime.
    """

    name: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    items: type | None = None
    read_only: bool = False

    @property
    def kind(self) -> type:
        return type(self.default)

    def as_declared(self, value: Any) -> Any:
        """``value`` as the parameter is declared: an integer for a double is the double
        meant (ROS types ``7`` as an integer, ``[1, 4]`` as an integer array); anything else
        as it is."""
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if (
            self.items is float
            and isinstance(value, (list, tuple))
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        ):
            return tuple(float(v) for v in value)
        return value

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to the parameter's type, or raise ValueError naming it."""
        if self.items is not None:
            return self._check_array(value)
        kind = self.kind
        if kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f'{self.name} must be true or false, got {value!r}')
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(f'{self.name} must be a string, got {value!r}')
            return value
        return self._check_number(value, self.name, kind)

    def _check_number(self, value: Any, name: str, kind: type) -> Any:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{name} must be a number, got {value!r}')
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(f'{name} must be an integer, got {value!r}')
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f'{name} must be finite, got {value!r}')
        unit = f' {self.unit}' if self.unit else ''
        if self.low is not None and value < self.low:
            raise ValueError(f'{name} must be >= {self.low}{unit}, got {value!r}')
        if self.high is not None and value > self.high:
            raise ValueError(f'{name} must be <= {self.high}{unit}, got {value!r}')
        return value

    def _check_array(self, value: Any) -> tuple[Any, ...]:
        what = 'strings' if self.items is str else 'numbers'
        # rclpy gives a double array as array.array('d'), a string array as a list.
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise ValueError(f'{self.name} must be a list of {what}, got {value!r}')
        if len(value) > MAX_ARRAY:
            raise ValueError(
                f'{self.name} must have at most {MAX_ARRAY} entries, got {len(value)}'
            )
        checked = []
        for k, item in enumerate(value):
            name = f'{self.name}[{k}]'
            if self.items is str:
                if not isinstance(item, str) or not item.strip():
                    raise ValueError(f'{name} must be a non-empty string, got {item!r}')
                checked.append(item)
            else:
                checked.append(self._check_number(item, name, float))
        return tuple(checked)


# The most entries an array parameter takes (accelerometers on one hull).
MAX_ARRAY = 32


_UNITS = {name: unit for name, unit, _, _ in PHYSICAL}
# The pairs uncertainty.<name>_min / _max (SI) of the node's worst case, from the engine's box.
UNCERTAINTY_PARAMETERS: tuple[ParameterSpec, ...] = tuple(
    spec
    for name, what, high, default_max in UNCERTAIN
    for spec in (
        ParameterSpec(
            f'uncertainty.{name}_min',
            0.0,
            _UNITS[name],
            f'Smallest {what} of the worst case (min = max: not uncertain)',
            0.0,
            high,
        ),
        ParameterSpec(
            f'uncertainty.{name}_max',
            default_max,
            _UNITS[name],
            f'Largest {what} of the worst case',
            0.0,
            high,
        ),
    )
)

PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('vehicle.length', 6.0, 'm', 'Hull length L', 1e-3, 1e4),
    ParameterSpec('vehicle.bending_stiffness', 1.1e6, 'N m^2', 'Bending stiffness EI', 1e-6, 1e15),
    ParameterSpec('vehicle.mass_per_length', 40.0, 'kg/m', 'Distributed mass m', 1e-6, 1e9),
    ParameterSpec(
        'vehicle.foundation_stiffness',
        2000.0,
        'N/m^2',
        'Winkler stiffness k of the flow per unit length',
        0.0,
        1e15,
    ),
    ParameterSpec(
        'vehicle.internal_damping_time',
        0.0,
        's',
        'Kelvin-Voigt retardation time E*/E of the hull material',
        0.0,
        1e3,
    ),
    ParameterSpec(
        'vehicle.external_damping',
        0.0,
        'N s/m^2',
        'Viscous damping c of the surrounding flow per unit length',
        0.0,
        1e12,
    ),
    ParameterSpec('payload.mass', 60.0, 'kg', 'Initial payload mass', 0.0, 1e9),
    ParameterSpec(
        'payload.position',
        3.0,
        'm',
        'Initial payload position from the clamped end (drag point)',
        0.0,
        1e4,
    ),
    ParameterSpec(
        'payload.rotary_inertia',
        0.0,
        'kg m^2',
        'Initial payload rotary inertia about the transverse axis',
        0.0,
        1e12,
    ),
    ParameterSpec(
        'support.stiffness',
        2.0e5,
        'N/m',
        'Intermediate support stiffness (0 for no support)',
        0.0,
        1e15,
    ),
    ParameterSpec(
        'support.rigid',
        False,
        '',
        'Make the intermediate support rigid (ignores support.stiffness)',
    ),
    ParameterSpec(
        'support.follows_payload',
        True,
        '',
        'Place the support at the payload, as the lumped mass of the source paper',
    ),
    ParameterSpec(
        'support.position',
        3.0,
        'm',
        'Support position from the clamped end when it does not follow the payload',
        0.0,
        1e4,
    ),
    ParameterSpec(
        'model.elements', DEFAULT_ELEMENTS, '', 'Finite elements along the hull', 2, 100
    ),
    ParameterSpec(
        'model.modes',
        DEFAULT_MODES,
        '',
        'Modes of the reduced model (0 for the full finite-element model)',
        0,
        48,
    ),
    ParameterSpec(
        'model.p_max',
        DEFAULT_P_MAX,
        '',
        'Largest dimensionless load P L^2 / EI searched for stability windows',
        1.0,
        1000.0,
    ),
    ParameterSpec(
        'monitor.warn_margin',
        0.2,
        '',
        'Margin 1 - thrust / critical thrust below which diagnostics warn',
        0.0,
        1.0,
    ),
    ParameterSpec(
        'monitor.stale_timeout',
        1.0,
        's',
        'Thrust older than this makes the state unknown and diagnostics stale (0: never stale)',
        0.0,
        3600.0,
    ),
    ParameterSpec(
        'monitor.diagnostics_period',
        1.0,
        's',
        'Period of /diagnostics, and how long a configuration holds before its '
        'deferred work starts',
        1e-2,
        60.0,
    ),
    ParameterSpec('monitor.hardware_id', 'hull', '', 'hardware_id reported in /diagnostics'),
    ParameterSpec(
        'vibration.topics',
        (),
        '',
        'Accelerometer topics (sensor_msgs/Imu, lateral acceleration in linear_acceleration.y), '
        'relative names, one per sensor; empty: no vibration input',
        items=str,
        read_only=True,
    ),
    ParameterSpec(
        'vibration.positions',
        (),
        'm',
        'Accelerometer positions from the clamped end, one per vibration topic',
        0.0,
        1e4,
        items=float,
        read_only=True,
    ),
    ParameterSpec(
        'identification.use',
        True,
        '',
        'Identified damping intervals replace the uncertainty.* damping intervals of the '
        'worst case',
    ),
    ParameterSpec(
        'identification.window',
        300.0,
        's',
        'Vibration identified at once (sample stamps): the first identification waits until '
        'the window is full',
        10.0,
        3600.0,
    ),
    ParameterSpec(
        'identification.period',
        60.0,
        's',
        'Sample-stamp time between two identifications of the sliding window',
        1.0,
        3600.0,
    ),
    ParameterSpec(
        'identification.stale_after',
        600.0,
        's',
        'An identification whose newest sample arrived longer ago than this is stale and no '
        'longer used',
        1.0,
        86400.0,
    ),
    ParameterSpec('identification.modes', 3, '', 'Lowest modes identified', 1, 6),
    ParameterSpec(
        'identification.frequency_tolerance',
        0.02,
        '',
        'Relative difference of an identified frequency from the updated model beyond which '
        '(and beyond 3 of its standard deviations) the model does not match the hull',
        1e-4,
        1.0,
    ),
    ParameterSpec(
        'identification.thrust_band',
        0.01,
        '',
        'Thrust changes smaller than this fraction of the critical thrust stay in one '
        'segment of constant thrust',
        0.0,
        0.5,
    ),
) + UNCERTAINTY_PARAMETERS

SPECS: dict[str, ParameterSpec] = {spec.name: spec for spec in PARAMETERS}
DEFAULTS: dict[str, Any] = {spec.name: spec.default for spec in PARAMETERS}


def validate(values: Mapping[str, Any], accelerometers: bool = True) -> dict[str, Any]:
    """Check every known parameter in ``values``; return the full set with defaults filled in.

    Raises ValueError naming the first bad parameter, or an unknown one, or both names of an
    uncertainty range whose minimum exceeds its maximum. With ``accelerometers`` False the
    ``vibration.*`` entries are taken as they are (the monitor checks them on their own: a
    wrong accelerometer turns its vibration input off, not its stability monitoring).
    """
    result = dict(DEFAULTS)
    for name, value in values.items():
        spec = SPECS.get(name)
        if spec is None:
            raise ValueError(f'unknown parameter {name!r}')
        result[name] = value if not accelerometers and spec.items else spec.check(value)
    vehicle_from(result)
    if result['model.modes'] > 2 * result['model.elements']:
        raise ValueError(
            f'model.modes must be <= 2 * model.elements = {2 * result["model.elements"]} '
            f'(the degrees of freedom), got {result["model.modes"]}'
        )
    physical_ranges_from(result)
    if accelerometers:
        check_vibration(result)
    return result


# rcl's topic name rules for a relative name (rcl_validate_topic_name): remappable, so that
# one file serves vehicles under any namespace.
RELATIVE_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*(?:/[A-Za-z_][A-Za-z0-9_]*)*')


def check_vibration(values: Mapping[str, Any]) -> None:
    """ValueError naming the problem unless the ``vibration.*`` entries of a full parameter
    set describe accelerometers on the hull: one position per topic, relative topic names
    said once each, positions on the hull."""
    topics, positions = values['vibration.topics'], values['vibration.positions']
    if len(topics) != len(positions):
        raise ValueError(
            f'vibration.positions must give one position per vibration.topics entry: '
            f'{len(topics)} topics, {len(positions)} positions'
        )
    for k, topic in enumerate(topics):
        if not RELATIVE_NAME.fullmatch(topic) or '__' in topic:
            raise ValueError(
                f'vibration.topics[{k}] = {topic!r} is not a relative ROS topic name (tokens '
                f'of letters, digits and single underscores, not starting with a digit, '
                f'joined by /)'
            )
    repeated = sorted({t for t in topics if topics.count(t) > 1})
    if repeated:
        raise ValueError(f'vibration.topics names {repeated[0]!r} more than once')
    length = values['vehicle.length']
    for k, x in enumerate(positions):
        if not 0.0 < x <= length:
            raise ValueError(
                f'vibration.positions[{k}] = {x!r} m is off the hull (0 < x <= '
                f'vehicle.length = {length!r} m; at the clamped end nothing moves)'
            )


def inert(name: str, base: Mapping[str, Any], varied: Collection[str]) -> str:
    """Why ``name`` changes nothing with the other parameters as in ``base`` (those of
    ``varied`` vary too), or '': a sweep or a distribution over it would show every point
    alike, or a probability of nothing, and a query's ``--set`` of it an answer that cannot
    move, without a word."""
    if name == 'support.position' and base['support.follows_payload']:
        return 'support.follows_payload is true, so the support sits at the payload'
    if name == 'support.stiffness' and base['support.rigid']:
        return 'support.rigid is true, so the support is rigid whatever its stiffness'
    if (
        name == 'support.position'
        and not base['support.rigid']
        and base['support.stiffness'] == 0.0
        and 'support.stiffness' not in varied
    ):
        return 'support.stiffness is 0, so there is no support'
    if (
        name == 'payload.position'
        and not {'payload.mass', 'payload.rotary_inertia'} & set(varied)
        and base['payload.mass'] == 0.0
        and base['payload.rotary_inertia'] == 0.0
    ):
        carried = base['support.follows_payload'] and (
            base['support.rigid']
            or base['support.stiffness'] > 0.0
            or 'support.stiffness' in varied
        )
        if not carried:
            return 'the payload has no mass or rotary inertia, and no support moves with it'
    return ''


def ros_literal(value: Any, kind: type) -> str:
    """``value`` written as ``ros2 param set`` and a YAML file read it as ``kind``: a double
    always with its point (``100000.0``, ``1.0e+15``: YAML reads ``1e5`` as a string),
    true/false, integers and quoted strings as they are."""
    if kind is bool:
        return str(value).lower()
    if kind is tuple:
        return '[' + ', '.join(ros_literal(v, type(v)) for v in value) + ']'
    if kind is float:
        text = repr(float(value))
        mantissa, e, exponent = text.partition('e')
        if e and '.' not in mantissa:
            text = f'{mantissa}.0e{exponent}'
        return text
    return repr(value)


def params_file_text(values: Mapping[str, Any], comment: str = '') -> str:
    """A ROS parameter file (``/**: ros__parameters: ...``) setting ``values`` (dotted names
    of the table, checked; each written as ROS reads it back, ``ros_literal``), with
    ``comment`` lines above it: an overlay for ``--params-file`` or ``--params``."""
    lines = [f'# {line}' for line in comment.splitlines()]
    lines += ['/**:', '  ros__parameters:']
    group = None
    for name, value in values.items():
        spec = SPECS.get(name)
        if spec is None:
            raise ValueError(f'unknown parameter {name!r}')
        value = spec.check(spec.as_declared(value))
        section, _, key = name.partition('.')
        if section != group:
            lines.append(f'    {section}:')
            group = section
        lines.append(f'      {key}: {ros_literal(value, spec.kind)}')
    return '\n'.join(lines) + '\n'


def markdown_table() -> str:
    """The parameter table as the Markdown table of doc/node.md (a test keeps them equal)."""
    rows = ['| name | default | unit | range | meaning |', '|---|---|---|---|---|']
    for spec in PARAMETERS:
        # As the YAML file and the ros2 command line write them.
        default = ros_literal(spec.default, spec.kind)
        bound = spec.items or spec.kind
        limits = (
            ''
            if spec.low is None
            else f'{ros_literal(spec.low, bound)} .. {ros_literal(spec.high, bound)}'
        )
        rows.append(f'| `{spec.name}` | {default} | {spec.unit} | {limits} | {spec.description} |')
    return '\n'.join(rows)


def physical_ranges_from(values: Mapping[str, Any]) -> PhysicalRanges:
    """The SI ranges of a parameter set (``uncertainty.<name>_min`` / ``_max``).

    A pair with min == max is not uncertain (the nominal value holds); missing names take
    their defaults. Raises ValueError when a minimum exceeds its maximum, or a value is bad.
    """
    ranges: dict[str, tuple[float, float]] = {}
    for name, unit, _, _ in PHYSICAL:
        low_name, high_name = f'uncertainty.{name}_min', f'uncertainty.{name}_max'
        low = SPECS[low_name].check(values.get(low_name, SPECS[low_name].default))
        high = SPECS[high_name].check(values.get(high_name, SPECS[high_name].default))
        if low > high:
            raise ValueError(f'{low_name} = {low!r} {unit} exceeds {high_name} = {high!r} {unit}')
        if low < high:
            ranges[name] = (low, high)
    return PhysicalRanges(**ranges)


def checked_ranges(vehicle: Vehicle, values: Mapping[str, Any]) -> PhysicalRanges:
    """``physical_ranges_from(values)``, refused (ValueError naming the parameter) where a
    range reaches beyond the engine's checked range for ``vehicle``."""
    ranges = physical_ranges_from(values)
    try:
        check_physical_ranges(vehicle, ranges)
    except RangeError as error:
        raise ValueError(f'uncertainty.{error.field}_max {error.detail}') from None
    return ranges


# The Vehicle's fields and the parameters that set them (support_stiffness also reads
# support.rigid), so that a refusal from the Vehicle names the parameter a user sets.
_VEHICLE_FIELDS = (
    ('length', 'vehicle.length'),
    ('bending_stiffness', 'vehicle.bending_stiffness'),
    ('mass_per_length', 'vehicle.mass_per_length'),
    ('foundation_stiffness', 'vehicle.foundation_stiffness'),
    ('retardation_time', 'vehicle.internal_damping_time'),
    ('external_damping', 'vehicle.external_damping'),
    ('payload_mass', 'payload.mass'),
    ('payload_position', 'payload.position'),
    ('payload_rotary_inertia', 'payload.rotary_inertia'),
    ('support_stiffness', 'support.stiffness'),
    ('support_position', 'support.position'),
    ('support_follows_payload', 'support.follows_payload'),
)


def vehicle_from(values: Mapping[str, Any]) -> Vehicle:
    """The Vehicle described by a full parameter set (see ``validate``).

    Raises ValueError naming the parameter (``payload.position``, not the Vehicle's field)
    where the values do not make a vehicle: a position off the hull.
    """
    fields = {field: values[name] for field, name in _VEHICLE_FIELDS}
    if values['support.rigid']:
        fields['support_stiffness'] = math.inf
    try:
        return Vehicle(**fields)
    except FieldError as error:
        raise ValueError(f'{dict(_VEHICLE_FIELDS)[error.field]} {error.detail}') from None


def model_settings_from(values: Mapping[str, Any]) -> ModelSettings:
    """The ModelSettings of a full parameter set (``model.modes`` 0 means the full model)."""
    modes = values['model.modes']
    return ModelSettings(
        values['model.elements'], modes if modes > 0 else None, values['model.p_max']
    )


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


# rcl_yaml_param_parser's scalars (parse.c, get_value): a quoted scalar is a string; a plain
# one is a boolean if it is one of these words, else an integer if strtol(base 0) reads all of
# it without overflow, else a double if strtod does (or .inf/.nan), else a string. YAML 1.1
# resolvers differ: PyYAML reads 1.0e12 as a string and 'on' as true in any case.
_ROS_TRUE = frozenset('Y y yes Yes YES true True TRUE on On ON'.split())
_ROS_FALSE = frozenset('N n no No NO false False FALSE off Off OFF'.split())
_ROS_INTEGER = re.compile(r'[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_ROS_DECIMAL = re.compile(r'[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?')
_ROS_HEX_FLOAT = re.compile(
    r'[+-]?0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?'
)
_ROS_SPECIAL = re.compile(r'[+-]?(?:inf|infinity|nan(?:\([0-9A-Za-z_]*\))?)', re.IGNORECASE)
_ROS_YAML_SPECIAL = {'.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan}
_ROS_YAML_SPECIAL.update(
    {
        f'{sign}{word}': (-math.inf if sign == '-' else math.inf)
        for sign in ('', '+', '-')
        for word in ('.inf', '.Inf', '.INF')
    }
)
_INT64 = 2**63


def _ros_scalar(text: str) -> Any:
    """A plain (unquoted) YAML scalar as rcl_yaml_param_parser types it."""
    if text in _ROS_TRUE:
        return True
    if text in _ROS_FALSE:
        return False
    if _ROS_INTEGER.fullmatch(text):
        digits = text.lstrip('+-')
        if digits[:2] in ('0x', '0X'):
            magnitude = int(digits[2:], 16)
        elif len(digits) > 1 and digits[0] == '0':
            magnitude = int(digits, 8)
        else:
            magnitude = int(digits)
        value = -magnitude if text.startswith('-') else magnitude
        if -_INT64 <= value < _INT64:
            return value
        # strtol overflows (ERANGE): strtod reads it next.
    if text in _ROS_YAML_SPECIAL:
        return _ROS_YAML_SPECIAL[text]
    if _ROS_DECIMAL.fullmatch(text) or _ROS_SPECIAL.fullmatch(text):
        value = float(text.replace('(', ' ').split(' ')[0]) if '(' in text else float(text)
    elif _ROS_HEX_FLOAT.fullmatch(text):
        value = float.fromhex(text)
    else:
        return text
    # strtod sets ERANGE on overflow and underflow; rcl then keeps the text as a string.
    overflow = math.isinf(value) and not _ROS_SPECIAL.fullmatch(text)
    underflow = abs(value) < sys.float_info.min and _nonzero_mantissa(text)
    return text if overflow or underflow else value


def _nonzero_mantissa(text: str) -> bool:
    body = text.lstrip('+-')
    if body[:2] in ('0x', '0X'):
        mantissa = re.split('[pP]', body[2:])[0]
    else:
        mantissa = re.split('[eE]', body)[0]
    return any(digit not in '0.' for digit in mantissa) and not _ROS_SPECIAL.fullmatch(text)


def _ros_tree(node: Any, where: str) -> Any:
    """A composed YAML node as rcl_yaml_param_parser reads it: mappings, lists, scalars."""
    import yaml

    if isinstance(node, yaml.MappingNode):
        tree: dict[str, Any] = {}
        for key, value in node.value:
            if not isinstance(key, yaml.ScalarNode):
                raise ValueError(f'{where}: a key must be a name, got {key.tag}')
            tree[key.value] = _ros_tree(value, where)
        return tree
    if isinstance(node, yaml.SequenceNode):
        return [_ros_tree(item, where) for item in node.value]
    if node.style in ("'", '"'):
        return node.value
    if node.value == '':
        line = node.start_mark.line + 1
        raise ValueError(f'{where}: no value at line {line}')
    return _ros_scalar(node.value)


def _node_pattern(key: str) -> re.Pattern[str]:
    """The fully qualified node names a section key applies to (``*`` one token, ``**`` any)."""
    parts = []
    for token in key.strip('/').split('/'):
        if token == '**':
            parts.append('(?:/[^/]+)*')
        elif token == '*':
            parts.append('/[^/]+')
        else:
            parts.append('/' + re.escape(token))
    return re.compile(''.join(parts))


def _sections(tree: Mapping[str, Any], prefix: str = '') -> list[tuple[str, Any]]:
    """(node name, ros__parameters) of every section, namespaces joined, in file order.

    A section that holds neither gives None in place of its parameters.
    """
    found: list[tuple[str, Any]] = []
    for key, value in tree.items():
        name = f'{prefix}/{str(key).strip("/")}'
        if isinstance(value, Mapping) and 'ros__parameters' in value:
            found.append((name, value['ros__parameters']))
        elif isinstance(value, Mapping) and any(isinstance(v, Mapping) for v in value.values()):
            found.extend(_sections(value, name))
        else:
            # Neither parameters nor a namespace of nodes: malformed if it names this node.
            found.append((name, None))
    return found


def _as_declared(name: str, value: Any) -> Any:
    """``value`` as the node declares it: an integer for a double is the double meant."""
    spec = SPECS.get(name)
    if spec is None:
        return value
    if spec.kind is int and isinstance(value, float):
        # ROS refuses a double for an integer parameter; so does this reading.
        raise ValueError(f'{name} must be an integer, got {value!r}')
    if isinstance(value, list):
        kinds = {type(v) for v in value}
        if len(kinds) > 1:
            # rcl_yaml_param_parser: a sequence holds one type.
            raise ValueError(f'{name} mixes types in one list: {value!r}')
        if any(isinstance(v, list) for v in value):
            raise ValueError(f'{name} must be a flat list, got {value!r}')
    return spec.as_declared(value)


def load_params_file(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Any]:
    """Read a ROS 2 parameter file and return the validated parameter set of ``node_name``.

    The file is read as ROS reads it for the node ``/<node_name>`` (rcl_yaml_param_parser's
    types: ``1.0e12`` is a double, a quoted ``'1.0'`` a string; ``/**``, ``/**/<node_name>``,
    ``<node_name>`` and ``/<node_name>`` sections apply, later ones over earlier ones), and an
    integer for a double parameter is taken as the double, as the node does.
    Raises ValueError on a malformed file or a bad value.
    """
    import yaml

    where = f'parameter file {str(path)!r}'
    try:
        raw = Path(path).read_bytes()
    except OSError as error:
        raise ValueError(f'cannot read {where}: {error.strerror}') from None
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as error:
        raise ValueError(f'{where} is not UTF-8 text (byte {error.start})') from None
    try:
        document = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as error:
        problem = getattr(error, 'problem', None) or 'not valid YAML'
        mark = getattr(error, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        raise ValueError(f'{where} is not valid YAML: {problem}{at}') from None
    except RecursionError:
        raise ValueError(f'{where} is nested too deeply') from None
    tree = None if document is None else _ros_tree(document, where)
    if not isinstance(tree, Mapping):
        raise ValueError(f'{where} must map node names to ros__parameters')
    merged: dict[str, Any] = {}
    found = False
    for name, section in _sections(tree):
        if not _node_pattern(name).fullmatch('/' + node_name):
            continue
        if not isinstance(section, Mapping):
            raise ValueError(f'section {name!r} of {where} has no ros__parameters mapping')
        # rcl reads an empty sequence as no value: the default holds.
        merged.update({k: v for k, v in _flatten(section).items() if v != []})
        found = True
    if not found:
        raise ValueError(f'{where} has no section for {node_name!r}')
    return validate({name: _as_declared(name, value) for name, value in merged.items()})
