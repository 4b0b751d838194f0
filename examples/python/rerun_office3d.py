#!/usr/bin/env python3
"""A rerun recording (``.rrd``) of the 3D office: its OctoMap's occupied voxels, the targets with
their covariance ellipsoids, ln Psi (mean over the targets) on a grid of its free space, the
metric utility over a plane at the targets' height and the next best view from a pose; with
``--log``, a run of a measurement log (``permap experiment --log``) as well. Needs the viz extra
(``pip install '.[viz]'``); open the file with ``rerun office3d.rrd``.

    python3 examples/python/rerun_office3d.py --out office3d.rrd [--log run.jsonl] [--backend cpu]
"""
import argparse
import pathlib

import permap
import permap.viz

SCENE = pathlib.Path(__file__).resolve().parents[1] / "scenes" / "office3d.json"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="the .rrd file to write")
    parser.add_argument("--scene", default=str(SCENE), help="the scene (default: the 3D office)")
    parser.add_argument("--backend", default="auto", choices=["auto", "gpu", "cpu", "reference"])
    parser.add_argument("--psi-resolution", type=int, default=60, help="grid cells along the longest side")
    parser.add_argument("--utility-resolution", type=int, default=60)
    parser.add_argument("--log", help="a measurement log whose first run is added")
    args = parser.parse_args()
    scene = permap.Scene.load(args.scene)
    pose = (3.0, 6.0, 1.2, 0.0, 0.0) if scene.dims == 3 else (3.0, 6.0, 0.0)
    permap.viz.record(
        scene,
        args.out,
        evaluator=permap.Evaluator(args.backend),
        psi_resolution=args.psi_resolution,
        utility_resolution=args.utility_resolution,
        pose=pose,
        measurements=permap.read_log(args.log) if args.log else None,
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
