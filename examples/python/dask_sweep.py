#!/usr/bin/env python3
"""The paper's simulated experiment split over a Dask cluster and merged into the summary of one run.

Each task runs a range of environments (``permap.experiment(..., env_range=(start, stop))``) in a
Dask worker; the parts come back pickled and ``permap.merge`` joins them into exactly the summary
(and, with ``--out``, the files) that one ``permap.experiment`` call gives. Any Dask cluster works
(``distributed.LocalCluster`` here; an SSH, SLURM or Kubernetes cluster the same way).

    python3 examples/python/dask_sweep.py --envs 8 --steps 10 --parts 4 --workers 2 [--out results]
"""
import argparse
import json

import permap


def split(envs, parts):
    """``parts`` contiguous ranges ``(start, stop)`` covering ``0..envs`` (at most ``envs`` of them)."""
    parts = max(1, min(parts, envs))
    bounds = [round(i * envs / parts) for i in range(parts + 1)]
    return [(a, b) for a, b in zip(bounds, bounds[1:]) if a < b]


def sweep(client, envs, parts, out=None, **experiment):
    """Runs ``permap.experiment(envs=envs, **experiment)`` as ``parts`` Dask tasks on ``client`` and
    merges them: the summary dict (and the files in ``out``) of one run."""
    futures = [
        client.submit(permap.experiment, envs=envs, env_range=r, pure=False, **experiment)
        for r in split(envs, parts)
    ]
    return permap.merge(client.gather(futures), out=out)


def main():
    from distributed import Client, LocalCluster

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="all", choices=["metric", "semantic", "all"])
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default=None, help="comma-separated (default: all)")
    p.add_argument("--parts", type=int, default=4)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    methods = args.methods.split(",") if args.methods else None
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, dashboard_address=None) as cluster, Client(cluster) as client:
        summary = sweep(client, args.envs, args.parts, out=args.out, task=args.task, steps=args.steps,
                        seed=args.seed, methods=methods, plots=args.out is not None)
    print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=2))


if __name__ == "__main__":
    main()
