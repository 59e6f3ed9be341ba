"""Vicinity shading of Dask arrays, exactly: bricks with halos, and direction shards.

``compute(array, ...)`` treats each chunk as a brick: its task reads the chunk grown by the halo
(the library's box for it, ``vicinity._grown``: r / spacing voxels per axis, clipped to the
array, no padding) and computes the chunk's light through the library's run plan (a placed
brick), which equals the whole in-memory run there (bit for bit on the CPU). The
result is a lazy Dask array with the input's chunks (an axis whose chunks are smaller than the
halo is first rechunked to chunks of at least the halo). It runs on any scheduler (threads,
``distributed.LocalCluster``, dask-jobqueue on Slurm, Kubernetes).

This is ``map_overlap``'s pattern (depth = halo, ``boundary="none"``, each block told where it
sits) written out with ``da.map_blocks`` over slices of the input, so that each task knows its
place in the whole array exactly.

With ``shards=N`` and a single chunk (a small volume, many directions), the direction set is cut
into N shards instead, each a task (the run plan of one shard, its sums kept in memory), and
their sums are added by a tree reduction before the one division.
"""

import numpy as np

import vicinity

__all__ = ["compute"]


def _brick(block, offset, whole, core, kwargs):
    return vicinity.compute_brick(block, offset, whole, core, axes="zyx", **kwargs)


def compute(
    array,
    spacing=(1.0, 1.0, 1.0),
    radius=100,
    radius_mm=None,
    directions=642,
    occlusion="partial",
    step_heuristic=True,
    backend="cpu",
    iso=None,
    shards=1,
    axes=None,
):
    """The light volume of the 3-D Dask array ``array`` as a lazy float32 Dask array with the
    same chunks and axis order. ``axes`` says which axis is x, as for ``vicinity.compute``:
    "zyx" (indexed [z, y, x], as OME-Zarr and most Zarr stores hold volumes) or "xyz"; it must be
    given. ``spacing`` is (sx, sy, sz) either way."""
    import dask
    import dask.array as da

    if array.ndim != 3:
        raise ValueError(f"a volume has 3 axes; this array has {array.ndim}")
    if vicinity._axes(axes, "vicinity.dask.compute") == "xyz":
        # The same lazy graph on the [z, y, x] view, turned back.
        zyx = array.transpose(2, 1, 0)
        kwargs = dict(spacing=spacing, radius=radius, radius_mm=radius_mm, directions=directions,
                      occlusion=occlusion, step_heuristic=step_heuristic, backend=backend,
                      iso=iso, shards=shards, axes="zyx")
        return compute(zyx, **kwargs).transpose(2, 1, 0)
    kwargs = dict(
        spacing=spacing,
        radius=radius,
        radius_mm=radius_mm,
        directions=directions,
        occlusion=occlusion,
        step_heuristic=step_heuristic,
        backend=backend,
        iso=iso,
    )
    if shards > 1:
        return _sharded(array, int(shards), kwargs)
    array = _at_least_the_halo(array, spacing, radius, radius_mm)
    whole = array.shape
    starts = [np.cumsum((0,) + c[:-1]) for c in array.chunks]
    rows = []
    for z0, nz in zip(starts[0], array.chunks[0]):
        row = []
        for y0, ny in zip(starts[1], array.chunks[1]):
            line = []
            for x0, nx in zip(starts[2], array.chunks[2]):
                lo = [int(z0), int(y0), int(x0)]
                size = [nz, ny, nx]
                grown_lo, grown_hi = vicinity._grown(lo, size, whole, kwargs)
                grown = array[tuple(slice(grown_lo[a], grown_hi[a]) for a in range(3))]
                core = tuple(
                    slice(lo[a] - grown_lo[a], lo[a] - grown_lo[a] + size[a]) for a in range(3)
                )
                task = dask.delayed(_brick, pure=True)(grown, tuple(grown_lo), whole, core, kwargs)
                line.append(da.from_delayed(task, shape=tuple(size), dtype=np.float32))
            row.append(line)
        rows.append(row)
    return da.block(rows)


def _at_least_the_halo(array, spacing, radius, radius_mm):
    """The array with every axis whose chunks are smaller than the halo rechunked to chunks of
    at least the halo: each task reads its chunk grown by the halo, so chunks far smaller than
    it would make a graph of many tasks each reading nearly the whole neighbourhood."""
    depth = vicinity.halo(spacing, radius, radius_mm, axes="zyx")
    small = {
        a: max(depth[a], max(array.chunks[a]))
        for a in range(3)
        if min(array.chunks[a][:-1] or array.chunks[a]) < min(depth[a], array.shape[a])
    }
    return array.rechunk(small) if small else array


def _sharded(array, count, kwargs):
    import dask
    import dask.array as da

    spacing = kwargs["spacing"]
    options = vicinity._options(**{k: v for k, v in kwargs.items() if k != "spacing"})

    def sums(volume, index):
        flat, dims, _ = vicinity._flat(volume, "zyx", "vicinity.dask.compute")
        return vicinity._native.shard_sums(
            flat, dims, vicinity._spacing(spacing), index, count, options
        )

    def add(a, b):
        return a + b

    def finish(total, shape):
        return vicinity._native.finish(total).reshape(shape)

    volume = array.rechunk(array.shape)
    parts = [dask.delayed(sums, pure=True)(volume, i) for i in range(count)]
    # A tree reduction: pairs, then pairs of pairs.
    while len(parts) > 1:
        parts = [
            dask.delayed(add, pure=True)(parts[i], parts[i + 1]) if i + 1 < len(parts) else parts[i]
            for i in range(0, len(parts), 2)
        ]
    light = dask.delayed(finish, pure=True)(parts[0], array.shape)
    return da.from_delayed(light, shape=array.shape, dtype=np.float32)
