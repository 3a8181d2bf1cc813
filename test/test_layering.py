"""The folders say the layers: engine < measure < core < ros < tools; no import goes up or round.

Every import in the package is read (ast, lazy ones inside functions too): a module may import
its own layer and the layers below it, and the third-party libraries its layer allows.
"""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / 'beck_monitor'

# Layer of each subpackage, lowest first. Only the ROS-facing tools (ROS_TOOLS) may use the
# ros layer. The package's own top-level modules (``python -m beck_monitor.query``) are entry
# points above every layer.
RANK = {'engine': 0, 'measure': 1, 'core': 2, 'ros': 3, 'tools': 4}
ENTRY = 5
# Third-party imports each layer may make (beyond the standard library and the layers below).
ROS = {
    'rclpy',
    'std_msgs',
    'geometry_msgs',
    'sensor_msgs',
    'std_srvs',
    'diagnostic_msgs',
    'rcl_interfaces',
    'builtin_interfaces',
    'ament_index_python',
}
# measure: what is learnt from vibration records (operational modal analysis, rosbag2 files
# read without ROS); tools: the design studies' distributed engine and reliability library.
_MEASURE = {'pyoma2', 'rosbags'}
ALLOWED = {
    'engine': {'numpy', 'scipy'},
    'measure': {'numpy', 'scipy'} | _MEASURE,
    'core': {'numpy', 'scipy', 'threadpoolctl', 'yaml'} | _MEASURE,
    'ros': {'numpy', 'scipy', 'threadpoolctl', 'yaml'} | _MEASURE | ROS,
    'tools': {
        'numpy',
        'scipy',
        'threadpoolctl',
        'yaml',
        'matplotlib',
        'tqdm',
        'dask',
        'distributed',
        'openturns',
        'pyarrow',
    }
    | _MEASURE,
}
# ROS-facing tools publish and subscribe themselves (STYLE: 'besides ... the scenario
# publisher'): the scenario publisher, the demo's live table and the vibration simulator's
# real-time publisher.
ROS_TOOLS = {
    'beck_monitor.tools.scenario',
    'beck_monitor.tools.demo',
    'beck_monitor.tools.simulate',
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for path in sorted(PACKAGE.rglob('*.py'))}


def _imports(path: Path, name: str) -> list[tuple[str, int]]:
    """(imported module, line) of every import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit('.', node.level - 1)[0] if node.level > 1 else package
                target = f'{base}.{node.module}' if node.module else base
            else:
                target = node.module or ''
            found.append((target, node.lineno))
            # ``from beck_monitor.core import params`` imports the module params.
            found += [(f'{target}.{alias.name}', node.lineno) for alias in node.names]
    return found


def _layer(module: str) -> str | None:
    parts = module.split('.')
    return parts[1] if len(parts) > 1 and parts[1] in RANK else None


def _rank(module: str) -> int:
    layer = _layer(module)
    return RANK[layer] if layer else ENTRY


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {
        name: {target for target, _ in _imports(path, name) if target in modules}
        for name, path in modules.items()
    }


def test_every_module_sits_in_a_layer():
    loose = [name for name in _modules() if _layer(name) is None and name.count('.') > 1]
    assert not loose, f'modules outside the layers: {loose}'
    present = {path.name for path in PACKAGE.iterdir() if (path / '__init__.py').exists()}
    assert present <= set(RANK), f'a subpackage outside the layers: {present - set(RANK)}'
    assert {'engine', 'core', 'ros', 'tools'} <= present


def test_no_import_goes_up_or_across_the_layers():
    wrong = []
    for name, path in _modules().items():
        layer = _layer(name)
        if layer is None:
            continue
        for target, line in _imports(path, name):
            if not target.startswith('beck_monitor'):
                continue
            target_layer = _layer(target)
            if target_layer is None and target != 'beck_monitor':
                wrong.append(f'{name}:{line} imports the entry point {target}')
            elif target_layer and RANK[target_layer] > RANK[layer]:
                wrong.append(f'{name}:{line} ({layer}) imports {target} ({target_layer})')
            elif target_layer == 'ros' and layer == 'tools' and name not in ROS_TOOLS:
                wrong.append(f'{name}:{line} is no ROS-facing tool but imports {target}')
    assert not wrong, '\n'.join(wrong)


def test_each_layer_imports_only_its_libraries():
    stdlib = set(sys.stdlib_module_names) | {'__future__'}
    wrong = []
    for name, path in _modules().items():
        layer = _layer(name)
        if layer is None:
            continue
        allowed = ALLOWED[layer] | (ROS if name in ROS_TOOLS else set())
        for target, line in _imports(path, name):
            top = target.split('.')[0]
            if top in stdlib or top == 'beck_monitor':
                continue
            if top not in allowed:
                wrong.append(f'{name}:{line} ({layer}) imports {target}')
    assert not wrong, '\n'.join(wrong)


def test_imports_form_no_cycle():
    graph = _graph()
    cycles = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for target in sorted(graph[node]):
            # A package's __init__ is imported with each of its modules: not an edge back.
            if node.startswith(target + '.'):
                continue
            if state.get(target) == 1:
                cycles.append(' -> '.join(stack[stack.index(target) :] + [target]))
            elif target not in state:
                visit(target)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not cycles, 'import cycles:\n' + '\n'.join(cycles)


def test_the_layer_test_sees_a_wrong_import(tmp_path, monkeypatch):
    # The reader itself: a lazy import of the node inside an engine function is found.
    source = tmp_path / 'beck_monitor' / 'engine' / 'bad.py'
    source.parent.mkdir(parents=True)
    source.write_text('def f():\n    from beck_monitor.ros import node\n    return node\n')
    found = _imports(source, 'beck_monitor.engine.bad')
    assert ('beck_monitor.ros.node', 2) in found
    assert _rank('beck_monitor.ros.node') > _rank('beck_monitor.engine.bad')


_NO_ENGINE = """
import sys
sys.argv = ['query'] + sys.argv[1:]
from beck_monitor.tools import query
loaded_on_import = sorted(m for m in ('numpy', 'scipy') if m in sys.modules)
try:
    code = query.main()
except SystemExit as exit:
    code = exit.code
loaded = sorted(m for m in ('numpy', 'scipy') if m in sys.modules)
print(repr((loaded_on_import, loaded, code)))
"""


@pytest.mark.parametrize(
    'arguments',
    [
        ['--elements', '1000'],
        ['--modes', '-1'],
        ['--thrust', 'nan', '--params', 'config/monitor.yaml'],
        ['--p-max', 'x'],
    ],
)
def test_query_refuses_bad_arguments_before_loading_the_engine(arguments):
    result = subprocess.run(
        [sys.executable, '-c', _NO_ENGINE, *arguments],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    on_import, loaded, code = ast.literal_eval(result.stdout.strip().splitlines()[-1])
    assert on_import == [] and loaded == [], result.stderr
    assert code == 2, result.stderr
    assert result.stderr.strip(), 'a refusal says why'
