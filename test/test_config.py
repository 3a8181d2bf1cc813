"""config/monitor.yaml is the parameter table of beck_monitor/core/params.py, as ROS reads it."""

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest
import yaml

from beck_monitor.core import params

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'monitor.yaml'
# rcl applies a section keyed '/**' to every node, whatever its namespace and name; a section
# keyed 'beck_monitor' applies only to /beck_monitor and is silently ignored under a namespace.
WILDCARD = '/**'


def _raw_values() -> dict[str, Any]:
    document = yaml.safe_load(CONFIG.read_text())
    flat: dict[str, Any] = {}

    def walk(tree: Mapping[str, Any], prefix: str) -> None:
        for key, value in tree.items():
            if isinstance(value, Mapping):
                walk(value, f'{prefix}{key}.')
            else:
                flat[f'{prefix}{key}'] = value

    walk(document[WILDCARD]['ros__parameters'], '')
    return flat


def test_config_file_equals_parameter_table_defaults():
    assert params.load_params_file(CONFIG) == params.DEFAULTS


def test_config_file_names_every_parameter_and_no_other():
    assert sorted(_raw_values()) == sorted(params.SPECS)


@pytest.mark.parametrize('spec', params.PARAMETERS, ids=lambda spec: spec.name)
def test_config_file_writes_each_value_with_the_parameter_type(spec):
    # ROS types a parameter by how YAML spells it: `1` declares an integer and then rejects a
    # double, and PyYAML reads `1.1e6` (no dot in the mantissa) as a string.
    value = _raw_values()[spec.name]
    if spec.items is not None:
        # An empty list is no value for rcl: the (empty) default holds.
        assert isinstance(value, list) and all(type(v) is spec.items for v in value)
        return
    assert type(value) is spec.kind, (
        f'{spec.name} is written as {value!r} ({type(value).__name__}), '
        f'expected a {spec.kind.__name__}'
    )


def test_config_file_has_one_section_keyed_for_every_namespace_and_node_name():
    document = yaml.safe_load(CONFIG.read_text())
    assert list(document) == [WILDCARD]
    assert list(document[WILDCARD]) == ['ros__parameters']


@pytest.mark.parametrize('node_name', [params.NODE_NAME, 'monitor_aft'])
def test_config_file_applies_to_any_node_name(node_name):
    assert params.load_params_file(CONFIG, node_name=node_name) == params.DEFAULTS


def test_the_parameter_table_in_the_docs_is_the_table_of_record():
    doc = (CONFIG.parent.parent / 'doc' / 'node.md').read_text()
    table = params.markdown_table()
    assert table in doc, (
        'doc/node.md must hold params.markdown_table() as it is: regenerate it with\n'
        "python -c 'from beck_monitor.core import params; print(params.markdown_table())'"
    )
    # Every parameter, and no other, appears in the documented table.
    documented = {row.split('`')[1] for row in table.splitlines()[2:]}
    assert documented == set(params.SPECS)


def test_the_parameter_table_writes_values_as_the_ros2_command_line_reads_them():
    import yaml

    for spec in params.PARAMETERS:
        if spec.items is not None:
            sample = (spec.low, spec.high) if spec.items is float else ('a', 'b_1')
            for value in (spec.default, sample):
                read = yaml.safe_load(params.ros_literal(value, spec.kind))
                assert read == list(value) and all(type(v) is spec.items for v in read)
            continue
        values = [spec.default] + ([] if spec.low is None else [spec.low, spec.high])
        for value in values:
            text = params.ros_literal(value, spec.kind)
            read = yaml.safe_load(text)  # as `ros2 param set` and a params file read it
            assert type(read) is spec.kind or (spec.kind is float and type(read) is float), (
                spec.name,
                text,
            )
            assert read == value, (spec.name, text)
    assert params.ros_literal(1e5, float) == '100000.0'
    assert params.ros_literal(1e-6, float) == '1.0e-06'


def test_a_written_parameter_file_reads_back_as_its_values(tmp_path):
    values = {
        'vehicle.length': 7,
        'vibration.topics': ['accelerometer_0', 'aft/accel'],
        'vibration.positions': [1, 6.5],
        'identification.window': 60.0,
        'monitor.hardware_id': 'hull 7',
        'support.rigid': True,
    }
    path = tmp_path / 'overlay.yaml'
    path.write_text(params.params_file_text(values, 'an overlay\nof two lines'))
    assert path.read_text().startswith('# an overlay\n# of two lines\n/**:\n')
    assert params.load_params_file(path) == params.validate(
        {name: params.SPECS[name].as_declared(v) for name, v in values.items()}
    )
    with pytest.raises(ValueError, match="unknown parameter 'vehicle.colour'"):
        params.params_file_text({'vehicle.colour': 'red'})
