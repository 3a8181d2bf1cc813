"""Scaling of the design studies on dask.distributed: 1 against 2 workers, and per-task cost.

Run: ``.venv/bin/python bench/studies.py [--quick]``. A sweep of the default vehicle
(config/monitor.yaml, 40 elements, 16 modes, p_max 150, first critical thrust only) over payload
mass 20-100 kg and position 1-5 m on a 50 x 50 grid (--quick: 20 x 20) runs on a LocalCluster of
one worker, then of two, each warmed up first (the workers import the engine) and timed without
the cluster's start. The per-task overhead is the wall time per task of tasks that do nothing,
on the two workers. The projection for 10^6 points divides by the rate per worker measured, for
N cores each running one worker. The load average is printed: on a shared machine the other
processes decide what the second worker can add.
"""

from __future__ import annotations

import os
from pathlib import Path
import sys
import tempfile
import time

from beck_monitor.core.params import load_params_file, model_settings_from
from beck_monitor.tools import cluster, sweep

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'monitor.yaml'
OVERHEAD_TASKS = 400


def _nothing(batch):
    return batch


def _evaluator() -> sweep.Evaluator:
    values = load_params_file(CONFIG)
    ranges = (sweep.Range('payload.mass', 20.0, 100.0), sweep.Range('payload.position', 1.0, 5.0))
    return sweep.Evaluator(
        tuple(values.items()),
        tuple(r.name for r in ranges),
        model_settings_from(values),
        ranges=ranges,
    )


def _timed_sweep(workers: int, count: int) -> tuple[float, int]:
    """Wall time of the sweep on ``workers`` workers, s, and its points."""
    evaluator = _evaluator()
    with cluster.open_cluster(workers=workers) as client:
        with tempfile.TemporaryDirectory() as folder:
            # Warm-up: every worker imports the engine and solves a few points.
            sweep.run_sweep(evaluator, sweep.Design('grid', 2), Path(folder) / 'w', client=client)
            start = time.perf_counter()
            summary = sweep.run_sweep(
                evaluator, sweep.Design('grid', count), Path(folder) / 's', client=client
            )
            return time.perf_counter() - start, summary.points


def _overhead() -> float:
    """Wall time per task of tasks that do nothing, on two workers, s."""
    with cluster.open_cluster(workers=2) as client:
        list(cluster.map_batches(client, _nothing, cluster.chunks(range(40), 1)))
        start = time.perf_counter()
        done = list(
            cluster.map_batches(client, _nothing, cluster.chunks(range(OVERHEAD_TASKS), 1))
        )
        assert len(done) == OVERHEAD_TASKS
        return (time.perf_counter() - start) / OVERHEAD_TASKS


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    count = 20 if '--quick' in argv else 50
    cores = os.cpu_count() or 1
    print(
        f'design sweep {count} x {count} points (payload mass x position, first critical '
        f'thrust, 16 modes); load average {os.getloadavg()[0]:.1f} on {cores} cores'
    )
    one, points = _timed_sweep(1, count)
    print(f'  1 worker : {one:6.2f} s  {points / one:7.1f} evaluations/s')
    two, _ = _timed_sweep(2, count)
    print(
        f'  2 workers: {two:6.2f} s  {points / two:7.1f} evaluations/s '
        f'({points / two / 2:.1f} per worker; speed-up {one / two:.2f}x)'
    )
    overhead = _overhead()
    per_point = one / points
    print(
        f'per-task overhead {1e3 * overhead:.1f} ms on 2 workers (a point costs '
        f'{1e3 * per_point:.1f} ms: a task of {cluster.MAX_BATCH} points spends '
        f'{100 * overhead / (overhead + cluster.MAX_BATCH * per_point):.1f} % on overhead)'
    )
    rate = points / one
    for n in (1, 2, 16, 64, 256):
        print(f'  10^6 points on {n:3d} cores: {1e6 / (rate * n) / 3600:7.2f} h')
    return 0


if __name__ == '__main__':
    sys.exit(main())
