#!/usr/bin/env python3
"""Scaling of pathguide.distributed: one scene rendered with 1 and 2 Ray workers.

For each worker count W it starts a local Ray instance with W CPUs (one render thread per chunk),
renders the scene with ``pathguide.distributed.render`` (training once on a worker, then W or
more chunks), checks the image against a local ``pathguide.render`` from the same cache bit for
bit, and reports the speed-up and the overheads: packing and putting the scene, the per-node
check, training, the cache's transfer (its put and each worker's load of it), task start (a
no-op task's round trip and the chunks' queueing), and the caller's merge. From those it
estimates, with the simple model below, the time of a 1920x1080, 4096 spp render on 8, 64 and
512 workers.

Model (one render thread per worker, one chunk per worker, the films merged one after another
on the caller, as ``pathguide.distributed`` does)::

    T(W) = T_fixed + T_train + (P * S / W) * c + t_task + W * (F / B + F * m)

with P pixels, S spp, c the measured render seconds per camera path of one thread, t_task the
measured task start, T_fixed the scene's pack/put/check, T_train the measured training, F the
film bytes per chunk (56 P), B the network bandwidth towards the caller (assumed, --bandwidth)
and m the measured merge seconds per byte. The chunks end together, so their films arrive
together and the merges do not overlap the rendering.

Usage (short run, what docs/DISTRIBUTED.md records):

    python bench/distributed_scaling.py --scene scenes/cbox-glossy/scene.xml --resolution 128x128 \\
        --spp 32 --integrator product --opt passes=3 --opt photons=50000 --opt importons=50000
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

import pathguide
import pathguide.distributed as distributed


def noop():
    return time.time()


def run(workers, args, options, cache):
    import ray

    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        # Task start: round trips of a no-op task, after a warm-up.
        task = ray.remote(num_cpus=1)(noop)
        ray.get([task.remote() for _ in range(workers)])
        trips = []
        for _ in range(10):
            t = time.time()
            ray.get(task.remote())
            trips.append(time.time() - t)
        scene = pathguide.Scene(args.scene, resolution=args.resolution)
        start = time.time()
        result = distributed.render(
            scene,
            integrator=args.integrator,
            spp=args.spp,
            seed=args.seed,
            chunks=args.chunks or workers,
            save_guiding=None if os.path.exists(cache) else cache,
            load_guiding=cache if os.path.exists(cache) else None,
            progress=False,
            **options,
        )
        wall = time.time() - start
    finally:
        ray.shutdown()
    d = result.stats["distributed"]
    chunks = d["chunks"]
    return {
        "workers": workers,
        "wall": wall,
        "seconds_training": result.stats["seconds_training"],
        "seconds_rendering": result.stats["seconds_rendering"],
        "seconds_pack": d["seconds_pack"],
        "seconds_put": d["seconds_put"],
        "seconds_check": d["seconds_check"],
        "seconds_merge": d["seconds_merge"],
        "cache_bytes": d["cache_bytes"],
        "scene_bytes": d["scene_bytes"],
        "film_bytes": d["film_bytes"],
        "chunks": len(chunks),
        "nodes_used": d["nodes_used"],
        "task_round_trip": statistics.median(trips),
        "queued_first_wave": statistics.median(c["seconds_queued"] for c in chunks[:workers]),
        "cache_load_per_task": statistics.median(c["seconds_training"] for c in chunks),
        "scene_load_per_worker": max(c["seconds_scene"] for c in chunks),
        "chunk_render_seconds": sum(c["seconds_rendering"] for c in chunks),
        "paths": result.stats["width"] * result.stats["height"] * result.stats["spp"],
        "result": result,
    }


def model(m, workers, training, width=1920, height=1080, spp=4096, bandwidth=1.25e9):
    """Seconds of the model in the module docs for `workers` workers."""
    per_path = m["chunk_render_seconds"] / m["paths"]  # one thread
    film = 24 + 56 * width * height
    merge_per_byte = m["seconds_merge"] / max(m["chunks"] * m["film_bytes"], 1)
    fixed = m["seconds_pack"] + m["seconds_put"] + m["seconds_check"]
    render = width * height * spp / workers * per_path + m["task_round_trip"] + m["cache_load_per_task"]
    merge = workers * (film / bandwidth + film * merge_per_byte)
    return {
        "workers": workers,
        "fixed": fixed,
        "training": training,
        "render": render,
        "merge": merge,
        "total": fixed + training + render + merge,
        "one_thread": width * height * spp * per_path,
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="scenes/cbox-glossy/scene.xml")
    p.add_argument("--resolution", default="128x128")
    p.add_argument("--spp", type=int, default=32)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--integrator", default="product")
    p.add_argument("--chunks", type=int, help="chunks per render (default: one per worker)")
    p.add_argument("--opt", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--bandwidth", type=float, default=1.25e9, help="bytes/s to the caller (default 10 GbE)")
    p.add_argument("--json", help="write the measurements and the model here")
    args = p.parse_args()
    w, h = (int(v) for v in args.resolution.split("x"))
    args.resolution = (w, h)
    options = dict(kv.split("=", 1) for kv in args.opt)
    cache = os.path.join(tempfile.mkdtemp(prefix="pathguide-bench-"), "cache.pgc")

    # W = 1 trains on its worker and saves the cache; W = 2 renders from the same cache, so the
    # two images are of the same field (and the training is measured once).
    one = run(1, args, options, cache)
    two = run(2, args, options, cache)
    scene = pathguide.Scene(args.scene, resolution=args.resolution)
    local = pathguide.render(scene, integrator=args.integrator, spp=args.spp, seed=args.seed, threads=1,
                             chunks=args.chunks or 1, load_guiding=cache, **options)
    same = one["result"].image.tobytes() == local.image.tobytes()
    local2 = pathguide.render(scene, integrator=args.integrator, spp=args.spp, seed=args.seed, threads=1,
                              chunks=args.chunks or 2, load_guiding=cache, **options)
    same2 = two["result"].image.tobytes() == local2.image.tobytes()

    print(f"scene {args.scene} {w}x{h}, {args.integrator}, {args.spp} spp, seed {args.seed}, options {options}")
    print(f"bit-identical to a local render from the same cache: 1 worker {same}, 2 workers {same2}")
    print(f"local render, 1 thread: {local.stats['seconds_rendering']:.2f} s rendering")
    rows = [("", "1 worker", "2 workers")]
    keys = [
        ("wall", "wall clock (s)"),
        ("seconds_rendering", "render phase (s)"),
        ("seconds_training", "training on a worker (s)"),
        ("seconds_pack", "scene pack (s)"),
        ("seconds_put", "scene put (s)"),
        ("seconds_check", "per-node check (s)"),
        ("cache_load_per_task", "cache load per chunk (s)"),
        ("scene_load_per_worker", "scene unpack+load per worker (s)"),
        ("task_round_trip", "no-op task round trip (s)"),
        ("queued_first_wave", "first chunks queued (s)"),
        ("seconds_merge", "merge on the caller (s)"),
        ("chunks", "chunks"),
        ("nodes_used", "nodes used"),
    ]
    for k, label in keys:
        fmt = (lambda v: f"{v}") if isinstance(one[k], int) else (lambda v: f"{v:.4f}")
        rows.append((label, fmt(one[k]), fmt(two[k])))
    for r in rows:
        print(f"{r[0]:36} {r[1]:>12} {r[2]:>12}")
    print(f"cache {one['cache_bytes']} bytes, scene {one['scene_bytes']} bytes, film {one['film_bytes']} bytes per chunk")
    print(f"speed-up 2 vs 1 worker: render phase {one['seconds_rendering'] / two['seconds_rendering']:.2f}x, "
          f"wall (1 worker trained, 2 loaded the cache) {one['wall'] / two['wall']:.2f}x")
    print(f"model: 1920x1080, 4096 spp, bandwidth to the caller {args.bandwidth / 1e9:.2f} GB/s")
    print(f"{'workers':>8} {'fixed':>8} {'train':>8} {'render':>10} {'merge':>8} {'total':>10} {'speed-up':>9} {'efficiency':>10}")
    estimates = []
    for n in (8, 64, 512):
        e = model(two, n, one["seconds_training"], bandwidth=args.bandwidth)
        e["speed_up"] = e["one_thread"] / e["total"]
        estimates.append(e)
        print(f"{n:>8} {e['fixed']:>8.2f} {e['training']:>8.2f} {e['render']:>10.1f} {e['merge']:>8.1f} "
              f"{e['total']:>10.1f} {e['speed_up']:>9.1f} {e['speed_up'] / n:>10.2f}")
    if args.json:
        out = {"one": {k: v for k, v in one.items() if k != "result"},
               "two": {k: v for k, v in two.items() if k != "result"}, "model": estimates,
               "bit_identical": [same, same2]}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0 if same and same2 else 1


if __name__ == "__main__":
    sys.exit(main())
