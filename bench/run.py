"""Run the benchmarks: bench/engine.py, robust.py, maps.py, latency.py, identify.py and studies.py.

Usage: ``python bench/run.py [--quick]``; the arguments are passed on to each benchmark's
``main``.
"""

import importlib.util
import inspect
from pathlib import Path
import sys

HERE = Path(__file__).resolve().parent
BENCHMARKS = ('engine', 'robust', 'maps', 'latency', 'identify', 'studies')


def _load(name: str):
    path = HERE / f'{name}.py'
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location(f'bench_{name}', path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    status = 0
    for name in BENCHMARKS:
        module = _load(name)
        if module is None:
            continue
        entry = getattr(module, 'main', None)
        if entry is None:
            print(f'bench/{name}.py has no main(); skipped', file=sys.stderr)
            status = status or 1
            continue
        takes_argv = bool(inspect.signature(entry).parameters)
        result = entry(argv) if takes_argv else entry()
        sys.stdout.flush()
        if isinstance(result, int) and result:
            status = status or result
        print()
    return status


if __name__ == '__main__':
    sys.exit(main())
