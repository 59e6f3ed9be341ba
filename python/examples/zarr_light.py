"""Reads a zarr (or OME-Zarr) volume lazily, computes its light volume with Dask, writes zarr.

    python zarr_light.py INPUT.zarr[/PATH] OUTPUT.zarr [--spacing SX SY SZ] [--radius R]
                         [--directions N] [--workers 2]

OME-Zarr: point INPUT at the multiscale's full-resolution array (e.g. image.ome.zarr/0) and
take the spacing from its `coordinateTransformations` scale (x, y, z). The array is indexed
[z, y, x] (a leading t or c axis of size 1 is dropped); its chunks are the bricks.
"""

import argparse

import dask.array as da
from dask.distributed import Client, LocalCluster

import vicinity.dask


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--spacing", type=float, nargs=3, default=(1.0, 1.0, 1.0))
    p.add_argument("--radius", type=float, default=100)
    p.add_argument("--directions", type=int, default=642)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    volume = da.from_zarr(args.input)
    while volume.ndim > 3 and volume.shape[0] == 1:
        volume = volume[0]
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True) as cluster:
        with Client(cluster):
            light = vicinity.dask.compute(
                volume,
                spacing=tuple(args.spacing),
                radius=args.radius,
                directions=args.directions,
                backend="cpu",
                axes="zyx",  # Zarr volumes (OME-Zarr among them) are stored [z, y, x]
            )
            da.to_zarr(light, args.output, overwrite=False)
    print(f"{args.input}: {volume.shape} in chunks {volume.chunksize} -> {args.output}")


if __name__ == "__main__":
    main()
