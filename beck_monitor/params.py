"""The monitor's parameters: one table shared by the node, its YAML file and the query tool.

Names, units, ranges and defaults live here once. The node declares ROS parameters from
``PARAMETERS``; ``query --params FILE`` reads the same YAML file (shaped
``/**: ros__parameters: ...``) without ROS. The ranges of the worst case over uncertain
parameters (``uncertainty.*``) are the engine's (``robust.UNCERTAINTY_PARAMETERS``), taken into
the table here.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Mapping

from beck_monitor.settings import (DEFAULT_ELEMENTS, DEFAULT_MODES, DEFAULT_P_MAX,
                                   ModelSettings)
from beck_monitor.vehicle import Vehicle

# ModelSettings is re-exported: a parameter set maps onto it (model_settings_from).
__all__ = ['ModelSettings', 'PARAMETERS', 'ParameterSpec', 'SPECS', 'DEFAULTS', 'validate',
           'vehicle_from', 'model_settings_from', 'load_params_file']

NODE_NAME = 'beck_monitor'


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: dotted ROS name, default (its type is the parameter's type), unit, range."""

    name: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None

    @property
    def kind(self) -> type:
        return type(self.default)

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to the parameter's type, or raise ValueError naming it."""
        kind = self.kind
        if kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f'{self.name} must be true or false, got {value!r}')
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(f'{self.name} must be a string, got {value!r}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{self.name} must be a number, got {value!r}')
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(f'{self.name} must be an integer, got {value!r}')
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f'{self.name} must be finite, got {value!r}')
        unit = f' {self.unit}' if self.unit else ''
        if self.low is not None and value < self.low:
            raise ValueError(f'{self.name} must be >= {self.low}{unit}, got {value!r}')
        if self.high is not None and value > self.high:
            raise ValueError(f'{self.name} must be <= {self.high}{unit}, got {value!r}')
        return value


# After ParameterSpec: robust builds its specs from it on first use, so this works in either
# import order (robust never imports params at module level).
from beck_monitor.robust import physical_ranges_from, UNCERTAINTY_PARAMETERS  # noqa: E402

PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('vehicle.length', 6.0, 'm', 'Hull length L', 1e-3, 1e4),
    ParameterSpec('vehicle.bending_stiffness', 1.1e6, 'N m^2', 'Bending stiffness EI', 1e-6, 1e15),
    ParameterSpec('vehicle.mass_per_length', 40.0, 'kg/m', 'Distributed mass m', 1e-6, 1e9),
    ParameterSpec('vehicle.foundation_stiffness', 2000.0, 'N/m^2',
                  'Winkler stiffness k of the flow per unit length', 0.0, 1e15),
    ParameterSpec('vehicle.internal_damping_time', 0.0, 's',
                  'Kelvin-Voigt retardation time E*/E of the hull material', 0.0, 1e3),
    ParameterSpec('vehicle.external_damping', 0.0, 'N s/m^2',
                  'Viscous damping c of the surrounding flow per unit length', 0.0, 1e12),
    ParameterSpec('payload.mass', 60.0, 'kg', 'Initial payload mass', 0.0, 1e9),
    ParameterSpec('payload.position', 3.0, 'm',
                  'Initial payload position from the clamped end (drag point)', 0.0, 1e4),
    ParameterSpec('payload.rotary_inertia', 0.0, 'kg m^2',
                  'Initial payload rotary inertia about the transverse axis', 0.0, 1e12),
    ParameterSpec('support.stiffness', 2.0e5, 'N/m',
                  'Intermediate support stiffness (0 for no support)', 0.0, 1e15),
    ParameterSpec('support.rigid', False, '',
                  'Make the intermediate support rigid (ignores support.stiffness)'),
    ParameterSpec('support.follows_payload', True, '',
                  'Place the support at the payload, as the lumped mass of the source paper'),
    ParameterSpec('support.position', 3.0, 'm',
                  'Support position from the clamped end when it does not follow the payload',
                  0.0, 1e4),
    ParameterSpec('model.elements', DEFAULT_ELEMENTS, '', 'Finite elements along the hull',
                  2, 100),
    ParameterSpec('model.modes', DEFAULT_MODES, '',
                  'Modes of the reduced model (0 for the full finite-element model)', 0, 48),
    ParameterSpec('model.p_max', DEFAULT_P_MAX, '',
                  'Largest dimensionless load P L^2 / EI searched for stability windows',
                  1.0, 1000.0),
    ParameterSpec('monitor.warn_margin', 0.2, '',
                  'Margin 1 - thrust / critical thrust below which diagnostics warn', 0.0, 1.0),
    ParameterSpec('monitor.stale_timeout', 1.0, 's',
                  'Thrust older than this makes the state unknown and diagnostics stale '
                  '(0: never stale)', 0.0, 3600.0),
    ParameterSpec('monitor.diagnostics_period', 1.0, 's',
                  'Period of /diagnostics, and how long a configuration holds before its '
                  'deferred work starts', 1e-2, 60.0),
    ParameterSpec('monitor.hardware_id', 'hull', '', 'hardware_id reported in /diagnostics'),
) + UNCERTAINTY_PARAMETERS

SPECS: dict[str, ParameterSpec] = {spec.name: spec for spec in PARAMETERS}
DEFAULTS: dict[str, Any] = {spec.name: spec.default for spec in PARAMETERS}


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Check every known parameter in ``values``; return the full set with defaults filled in.

    Raises ValueError naming the first bad parameter, or an unknown one, or both names of an
    uncertainty range whose minimum exceeds its maximum.
    """
    result = dict(DEFAULTS)
    for name, value in values.items():
        spec = SPECS.get(name)
        if spec is None:
            raise ValueError(f'unknown parameter {name!r}')
        result[name] = spec.check(value)
    vehicle_from(result)
    if result['model.modes'] > 2 * result['model.elements']:
        raise ValueError(
            f"model.modes must be <= 2 * model.elements = {2 * result['model.elements']} "
            f"(the degrees of freedom), got {result['model.modes']}")
    physical_ranges_from(result)
    return result


def vehicle_from(values: Mapping[str, Any]) -> Vehicle:
    """The Vehicle described by a full parameter set (see ``validate``)."""
    stiffness = math.inf if values['support.rigid'] else values['support.stiffness']
    return Vehicle(
        length=values['vehicle.length'],
        bending_stiffness=values['vehicle.bending_stiffness'],
        mass_per_length=values['vehicle.mass_per_length'],
        foundation_stiffness=values['vehicle.foundation_stiffness'],
        retardation_time=values['vehicle.internal_damping_time'],
        external_damping=values['vehicle.external_damping'],
        payload_mass=values['payload.mass'],
        payload_position=values['payload.position'],
        payload_rotary_inertia=values['payload.rotary_inertia'],
        support_stiffness=stiffness,
        support_position=values['support.position'],
        support_follows_payload=values['support.follows_payload'])


def model_settings_from(values: Mapping[str, Any]) -> ModelSettings:
    """The ModelSettings of a full parameter set (``model.modes`` 0 means the full model)."""
    modes = values['model.modes']
    return ModelSettings(values['model.elements'], modes if modes > 0 else None,
                         values['model.p_max'])


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def load_params_file(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Any]:
    """Read a ROS 2 parameter file and return the validated parameter set of ``node_name``.

    Accepts the node's own section, ``/<node_name>`` and the ``/**`` wildcard, as ROS does.
    Raises ValueError on a malformed file or a bad value.
    """
    import yaml

    try:
        text = Path(path).read_text()
    except OSError as error:
        raise ValueError(f'cannot read parameter file {str(path)!r}: {error.strerror}') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f'parameter file {str(path)!r} is not valid YAML: {error}') from None
    if not isinstance(document, Mapping):
        raise ValueError(f'parameter file {str(path)!r} must map node names to ros__parameters')
    merged: dict[str, Any] = {}
    found = False
    for key in ('/**', node_name, '/' + node_name):
        section = document.get(key)
        if section is None:
            continue
        if not isinstance(section, Mapping) or not isinstance(
                section.get('ros__parameters'), Mapping):
            raise ValueError(f'section {key!r} of {str(path)!r} has no ros__parameters mapping')
        merged.update(_flatten(section['ros__parameters']))
        found = True
    if not found:
        raise ValueError(f'parameter file {str(path)!r} has no section for {node_name!r}')
    return validate(merged)
