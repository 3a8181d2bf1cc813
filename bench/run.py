"""Run the benchmarks: bench/engine.py, robust.py, sensitivity.py, maps.py, latency.py,
identify.py and studies.py.

Usage: ``python bench/run.py [--quick]``; the arguments are passed on to each benchmark. Each
runs as a script in a process of its own, as it would alone: its timings do not carry the
previous one's memory, and the design studies' workers can take its functions by value.
"""

from pathlib import Path
import subprocess
import sys

HERE = Path(__file__).resolve().parent
BENCHMARKS = ('engine', 'robust', 'sensitivity', 'maps', 'latency', 'identify', 'studies')


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    status = 0
    for name in BENCHMARKS:
        path = HERE / f'{name}.py'
        if not path.is_file():
            continue
        result = subprocess.run([sys.executable, str(path), *argv], check=False)
        if result.returncode:
            print(f'bench/{name}.py exited {result.returncode}', file=sys.stderr)
            status = status or result.returncode
        print(flush=True)
    return status


if __name__ == '__main__':
    sys.exit(main())
