"""Speed of `kilotwin reproduce straight`: a scaled run on 1 and N workers, extrapolated.

Runs the straight protocol (planar, protocol time limits) for a subset of the trials
once per worker count, each in a fresh folder, and prints: trial wall times by size,
model build (compile) time against trial time, wall time and parallel efficiency, and
an extrapolation to the full 70-trial reproduction (10 trials per size, 1x1..7x7).

    python bench/reproduce_speed.py                     # sizes 1-7, 1 trial each, 1 and 2 workers
    python bench/reproduce_speed.py --trials 2 --duration 200
    python bench/reproduce_speed.py --full --workers 2      # the whole straight protocol

CPU seconds are printed beside the wall times (this machine is shared, so wall times
move with other people's load): the workers' own CPU during the trials, and this
process's (the client that saves the records and the table, with Dask's scheduler).
"""

from __future__ import annotations

import argparse
import heapq
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from kilotwin.experiments.reproduce import runner
from kilotwin.experiments.reproduce.trials import (
    PROTOCOLS,
    Settings,
    parse_sizes,
    plan,
    scenario_for,
)


def build_time_s(settings: Settings, size: tuple[int, int], repeats: int = 3) -> float:
    """Median time to build one trial's parts (MjSpec, compile, firmware) without running it,
    each build compiling its model (the process's model cache emptied first)."""
    from kilotwin.models import lattice
    from kilotwin.twin.trial import Trial

    spec = plan(settings, [size], 1)[0]
    scenario = scenario_for(spec, settings)
    times = []
    for _ in range(repeats):
        lattice._MODELS.clear()  # a cold build: a worker's first trial of this size
        t0 = time.perf_counter()
        Trial(scenario)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def workers_cpu_s(backend) -> float:
    """CPU seconds spent so far by the backend's workers (this process when serial)."""
    client = getattr(backend, "client", None)
    return _cpu_s() if client is None else sum(client.run(_cpu_s).values())


def greedy_makespan_s(durations: list[float], workers: int) -> float:
    """Finish time of the trials run in the given order, each on the first free worker."""
    free = [0.0] * workers
    for d in durations:
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1-7")
    parser.add_argument("--trials", type=int, default=1, help="trials per size (default 1)")
    parser.add_argument("--duration", type=float, help="cap the time limit (s)")
    parser.add_argument("--workers", default="1,2", help="worker counts to compare")
    parser.add_argument("--full-trials", type=int, default=PROTOCOLS["straight"].trials)
    parser.add_argument(
        "--full",
        action="store_true",
        help="the whole protocol: --full-trials per size, its own time limits",
    )
    args = parser.parse_args()
    if args.full:
        args.trials, args.duration = args.full_trials, None
    sizes = parse_sizes(args.sizes)
    counts = [int(w) for w in args.workers.split(",")]
    settings = Settings("straight", duration_s=args.duration)
    specs = plan(settings, sizes, args.trials)
    print(f"{len(specs)} trials ({args.sizes}, {args.trials} per size), planar, load average")
    print(f"before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    walls: dict[int, float] = {}
    per_trial: dict[int, dict[str, dict]] = {}
    for n in counts:
        with tempfile.TemporaryDirectory(prefix="reproduce-bench-") as tmp:
            t0 = time.perf_counter()
            with runner.open_backend(n) as backend:
                started = time.perf_counter() - t0
                w0, c0 = workers_cpu_s(backend), _cpu_s()
                summary = runner.reproduce(settings, specs, Path(tmp), backend, progress=False)
                w1, c1 = workers_cpu_s(backend), _cpu_s()
            total = time.perf_counter() - t0
            per_trial[n] = {r["key"]: r for r in runner.records_for(Path(tmp))}
        walls[n] = summary.wall_s
        print(
            f"workers {n}: {summary.wall_s:.1f} s for the trials, {started:.1f} s cluster "
            f"start, {total:.1f} s in all; load average now {os.getloadavg()[0]:.2f}"
        )
        client_cpu = c1 - c0 - (w1 - w0 if n == 0 else 0.0)
        print(
            f"  CPU during the trials: workers {w1 - w0:.1f} s ({(w1 - w0) / summary.wall_s:.2f}"
            f" cores busy of {max(n, 1)}), client {client_cpu:.1f} s"
        )
    base = counts[0]
    print("\nsize  status(es)          sim s   wall s (1 worker)  wall/sim s  build s  build/trial")
    by_size: dict[str, list[dict]] = {}
    for r in per_trial[base].values():
        r["size_dims"] = (r["rows"], r["cols"])
        by_size.setdefault(r["size"], []).append(r)
    for size, recs in sorted(by_size.items(), key=lambda kv: kv[1][0]["n_modules"]):
        build = build_time_s(settings, (recs[0]["rows"], recs[0]["cols"]))
        wall = statistics.mean(r["wall_s"] for r in recs)
        sim = statistics.mean(r["simulated_s"] for r in recs)
        status = ",".join(sorted({r["status"] for r in recs}))
        print(
            f"{size:5} {status:18} {sim:6.0f}  {wall:10.1f}          {wall / sim:8.4f}   "
            f"{build:6.3f}   {100 * build / wall:5.2f} %"
        )
    rates = {
        size: statistics.mean(r["wall_s"] / r["simulated_s"] for r in recs)
        for size, recs in by_size.items()
    }
    busy = {n: sum(r["wall_s"] for r in per_trial[n].values()) for n in counts}
    for n in counts[1:]:
        eff = walls[base] * base / (n * walls[n])
        ideal = greedy_makespan_s([per_trial[base][s.key]["wall_s"] for s in specs], n)
        print(
            f"\nparallel efficiency, {n} vs {base} worker(s): {eff:.2f} "
            f"({walls[base]:.1f} s vs {walls[n]:.1f} s; ideal {n}-worker schedule of the "
            f"{base}-worker trial times: {ideal:.1f} s, efficiency {walls[base] / (n * ideal):.2f})"
        )
        print(
            f"sum of trial wall times: {busy[base]:.1f} s on {base} worker(s), {busy[n]:.1f} s "
            f"on {n} (ratio {busy[n] / busy[base]:.2f}: above 1 = trials slowed by CPU contention)"
        )
    # Extrapolation to the full run from the wall time per simulated second of each size,
    # between every trial ending at success_s (simulated) and every trial reaching its T.
    success_s = 170.0  # 120 cm at the measured ~0.7 cm/s
    for label, seconds in (
        (f"every trial ends at {success_s:.0f} s simulated", lambda size: success_s),
        (
            "every trial runs to the protocol's T",
            lambda size: PROTOCOLS["straight"].scenario(*by_size[size][0]["size_dims"]).duration_s,
        ),
    ):
        serial = sum(args.full_trials * rate * seconds(size) for size, rate in rates.items())
        parts = []
        for n in counts[1:]:
            eff = walls[base] * base / (n * walls[n])
            parts.append(
                f"{n} workers {serial / n / 60:.1f} min at efficiency 1, "
                f"{serial / (n * eff) / 60:.1f} min at the measured {eff:.2f}"
            )
        print(f"full run, {label}: 1 worker {serial / 60:.1f} min; " + "; ".join(parts))


if __name__ == "__main__":  # LocalCluster worker processes import this file: keep the guard
    main()
