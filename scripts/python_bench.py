#!/usr/bin/env python3
"""The Python package against `permap bench` on the same workload and path, side by side in one
run, and against a vectorised NumPy implementation of the same utility (scripts/numpy_baseline.py).

The workload is `permap bench`'s utility workload: its seeded standard scene (2D, 10 targets, 10
occluders, 2 lights, 50 previous poses) and N seeded candidates (permap.standard_workload). For
each path it runs rounds of: `permap bench --workloads utility,utilities` (Evaluator::best and
Evaluator::utilities, median of 5 after a warm-up), then from Python `ev.best` (the same call) and `ev.utility` (every candidate's
utility back as a float64 array), each the median of 5 after a warm-up, from a float64 (N, 3)
array; it reports the median over the rounds (and each round, to show the machine's drift). Then the NumPy utility
(median of 3) and its largest difference from `ev.utility`.

    python3 scripts/python_bench.py [--n 1000000] [--paths cpu,gpu] [--rounds 3] [--permap target/release/permap]
"""
import argparse
import json
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

import permap

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import numpy_baseline  # noqa: E402


def median_seconds(f, repeats):
    f()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def cli_bench(binary, n, path):
    """The bench's `utility` (Evaluator::best) and `utilities` (Evaluator::utilities) rows."""
    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "bench.json"
        subprocess.run([binary, "bench", "--workloads", "utility,utilities", "--sizes", str(n), "--paths", path, "--repeats", "5",
                        "--json", str(out)], check=True, capture_output=True, text=True)
        report = json.loads(out.read_text())
    seconds = {}
    for workload in ("utility", "utilities"):
        (row,) = [r for r in report["rows"] if r["path"] == path and r["workload"] == workload and r["size"] == n]
        seconds[workload] = row["seconds"]
    return seconds, report


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1_000_000)
    p.add_argument("--paths", default="cpu,gpu")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--permap", default=str(pathlib.Path(__file__).resolve().parents[1] / "target" / "release" / "permap"))
    args = p.parse_args()
    scene, cands = permap.standard_workload(args.n)
    print(f"python {platform.python_version()}, numpy {np.__version__}, permap {permap.__version__}; {args.n} candidates")
    print(f"{'path':<5} {'call':<36} {'median':>10}  ratio to the bench row it repeats")
    utilities = None
    for path in args.paths.split(","):
        try:
            ev = permap.Evaluator(path)
        except permap.NoAdapterError as e:
            print(f"{path}: skipped ({e})")
            continue
        # Rounds of (the bench, then the package), so that both see the same machine load.
        # Each Python call and the bench row timing the same Evaluator call.
        pairs = [("ev.best(scene, cands)", "permap bench utility"), ("ev.utility(scene, cands)", "permap bench utilities")]
        rows = {name: [] for pair in pairs for name in pair}
        for _ in range(args.rounds):
            seconds, report = cli_bench(args.permap, args.n, path)
            rows["permap bench utility"].append(seconds["utility"])
            rows["permap bench utilities"].append(seconds["utilities"])
            rows["ev.best(scene, cands)"].append(median_seconds(lambda: ev.best(scene, cands), 5))
            rows["ev.utility(scene, cands)"].append(median_seconds(lambda: ev.utility(scene, cands), 5))
        print(f"# {path}: {ev.describe()}; machine: {report['machine']}; load average {os.getloadavg()[0]:.1f}")
        for py, bench_name in pairs:
            bench = statistics.median(rows[bench_name])
            for name in (bench_name, py):
                s = statistics.median(rows[name])
                each = ", ".join(f"{v * 1e3:.0f}" for v in rows[name])
                print(f"{path:<5} {name:<36} {s * 1e3:>8.1f} ms  {s / bench:5.2f}   (rounds: {each} ms)")
        if utilities is None:
            utilities = ev.utility(scene, cands)
    sd = scene.to_dict()
    numpy_s = median_seconds(lambda: numpy_baseline.metric_utility(sd, cands), 3)
    print(f"{'numpy':<5} {'numpy_baseline.metric_utility':<36} {numpy_s * 1e3:>8.1f} ms")
    if utilities is not None:
        u = numpy_baseline.metric_utility(sd, cands)
        diff = np.abs(u - utilities)
        print(f"numpy vs ev.utility: max |difference| {diff.max():.2e} (largest utility {u.max():.3f}); "
              f"{int((diff > 1e-4 * np.maximum(1, u)).sum())} candidates differ by more than 1e-4 relative")
    print(f"cpu count: {os.cpu_count()}")


if __name__ == "__main__":
    main()
