"""Render one image across the machines of a Ray cluster: train once, ship the cache, merge.

:func:`render` is :func:`pathguide.render` on a Ray cluster (``pip install ray``)::

    import pathguide.distributed
    result = pathguide.distributed.render("scenes/cbox/scene.xml", integrator="product", spp=256, seed=1)
    result.image, result.variance, result.stats["distributed"]["chunks"]

What it does:

1. It connects to the cluster at ``address`` (or ``$RAY_ADDRESS``), or starts a local one.
2. It packs the scene's folder (the scene file's directory with everything under it: meshes,
   textures) and puts it in Ray's object store; every worker unpacks it into a temporary
   directory of its own (``$PATHGUIDE_WORK_DIR`` or the system's), so no shared file system is
   needed. Files the scene reads from outside its folder are not shipped.
3. It checks, with one task on every node, that the scene loads there (and that a given guiding
   cache fits it): a failure is one :class:`DistributedError` naming the worker and the file.
4. Integrators that learn (``vorba``, ``product``, ``guided``) are trained once, on one worker,
   unless ``load_guiding`` gives a cache; the cache (``save_guiding``'s bytes) goes to the object
   store and every chunk renders from it, frozen. ``guided`` learns while it renders: here it
   learns in a render of ``train_spp`` samples per pixel on one worker, and the distributed
   render then uses that field frozen, as ``pathguide.render(..., load_guiding=...)`` does (so it
   is not the image of a learning ``guided`` render). ``ppg`` has no cache and is refused.
5. The samples are split into chunks, the passes of a local render (``chunks=None``: the
   renderer's own passes; ``chunks=N``: ``ceil(spp / N)`` samples per pixel each); each chunk is
   a Ray task that renders the sample indices ``[first, end)`` of every pixel and returns its
   film's exact sums. The caller adds the films in chunk order from a zero film, which is the
   order a local render adds its passes in, so the image and variance are **bit-identical** to
   ``pathguide.render(scene, integrator, spp=spp, seed=seed, load_guiding=cache, chunks=chunks)``
   (the merge rule; see ``render::integrator``'s module docs).

A worker killed while it renders is replaced by Ray and its chunk rendered again (``max_retries``);
the image is the same. Ctrl-C cancels the tasks and raises ``KeyboardInterrupt``; nothing is
returned. A progress bar over the chunks is drawn on stderr when it is a terminal.

From the shell: ``python -m pathguide.distributed SCENE.xml --spp 256 -o out.exr [--ray ADDRESS]``.
"""

import argparse
import atexit
import hashlib
import io
import os
import shutil
import socket
import sys
import tarfile
import tempfile
import time

import pathguide
from . import _native

__all__ = ["DistributedError", "render"]

#: The renderer's integrator registry, by name.
_REGISTRY = {e["name"]: e for e in _native.integrators()}
#: Integrators whose guiding is trained once and shipped as a cache.
LEARNING = tuple(n for n, e in _REGISTRY.items() if e["cache"])


class DistributedError(pathguide.PathguideError):
    """A distributed render failed: the message names the worker(s) and the file.

    ``worker`` is the worker that failed (``None`` when none did) and ``detail`` what failed there.
    """

    def __init__(self, message, worker=None, detail=None):
        super().__init__(message)
        self.worker, self.detail = worker, detail


# ---------------------------------------------------------------------------------------------
# Worker side: tasks and what a worker process keeps between them.

#: Per worker process: unpacked scenes {(scene key, file, defines, resolution): (folder, Scene)}
#: and caches written to disk {cache key: path}.
_SCENES = {}
_CACHES = {}
_WORK_DIRS = []


def _cleanup():
    for d in _WORK_DIRS:
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_cleanup)


def _worker_name():
    """This worker, as error messages and statistics name it."""
    node = "?"
    try:
        import ray

        node = ray.get_runtime_context().get_node_id()[:8]
        ip = ray.util.get_node_ip_address()
    except Exception:  # outside Ray
        ip = "?"
    return f"worker {ip} ({socket.gethostname()}, node {node}, pid {os.getpid()})"


def _work_dir():
    root = os.environ.get("PATHGUIDE_WORK_DIR") or tempfile.gettempdir()
    d = tempfile.mkdtemp(prefix="pathguide-", dir=root)
    _WORK_DIRS.append(d)
    return d


class _Remote:
    """What a task knows about the caller's scene, to load it on a worker."""

    def __init__(self, key, folder, file, defines, resolution):
        self.key, self.folder, self.file = key, folder, file
        self.defines, self.resolution = defines, resolution


def _fail(what, message, local_dir, caller_folder):
    """A worker's error with the worker named and its paths mapped to the caller's."""
    if local_dir:
        message = message.replace(local_dir, caller_folder)
    worker = _worker_name()
    return DistributedError(f"{worker} {what}: {message}", worker=worker, detail=f"{what}: {message}")


def _scene(remote, scene_blob):
    """The scene on this worker (unpacked and loaded once per worker process)."""
    key = (remote.key, remote.file, tuple(sorted(remote.defines.items())), remote.resolution)
    if key in _SCENES:
        return _SCENES[key]
    try:
        d = _work_dir()
        with tarfile.open(fileobj=io.BytesIO(scene_blob), mode="r:") as tar:
            if sys.version_info >= (3, 12) or hasattr(tarfile, "data_filter"):
                tar.extractall(d, filter="data")
            else:  # pragma: no cover - old Pythons: refuse members that leave the folder
                for m in tar.getmembers():
                    if m.name.startswith("/") or ".." in m.name.split("/"):
                        raise OSError(f"unsafe path in the scene archive: {m.name}")
                tar.extractall(d)
    except OSError as e:
        worker = _worker_name()
        detail = f"cannot unpack the scene {remote.folder}: {e}"
        raise DistributedError(f"{worker} {detail}", worker=worker, detail=detail) from None
    try:
        scene = pathguide.Scene(
            os.path.join(d, remote.file), defines=remote.defines or None, resolution=remote.resolution
        )
    except pathguide.PathguideError as e:
        raise _fail("cannot load the scene", str(e), d, remote.folder) from None
    _SCENES[key] = (d, scene)
    return d, scene


def _cache_file(cache_key, cache_blob):
    """The guiding cache on this worker's disk (written once per worker process)."""
    if cache_blob is None:
        return None
    if cache_key not in _CACHES:
        path = os.path.join(_work_dir(), "guiding.pgc")
        with open(path, "wb") as f:
            f.write(cache_blob)
        _CACHES[cache_key] = path
    return _CACHES[cache_key]


def _check_task(remote, scene_blob, cache_key, cache_blob, integrator, spp, chunks, options):
    """One per node: load the scene (and the cache), return the film size and the chunks."""
    start = time.time()
    d, scene = _scene(remote, scene_blob)
    loaded = time.time()
    cache = _cache_file(cache_key, cache_blob)
    if cache is not None:
        try:
            pathguide.train(scene, integrator=integrator, threads=1, load_guiding=cache, **options)
        except pathguide.PathguideError as e:
            raise _fail("refuses the guiding cache", str(e).replace(cache, "<the guiding cache>"), d, remote.folder)
    train_later = cache is None and integrator in LEARNING
    passes = None
    if not train_later:
        passes = _native._sample_passes(
            scene, integrator, spp, chunks=chunks, load_guiding=cache or None, **options
        )
    return {
        "worker": _worker_name(),
        "width": scene.width,
        "height": scene.height,
        "spp": spp if spp is not None else scene.spp,
        "passes": passes,
        "seconds_scene": loaded - start,
        "seconds_cache": time.time() - loaded,
    }


def _train_task(remote, scene_blob, integrator, seed, threads, train_spp, options):
    """Train the guiding once; return the cache's bytes and the training render's statistics."""
    d, scene = _scene(remote, scene_blob)
    path = os.path.join(_work_dir(), "trained.pgc")
    spp = train_spp if integrator == "guided" else 1
    try:
        result = pathguide.render(
            scene, integrator=integrator, spp=spp, seed=seed, threads=threads, save_guiding=path, **options
        )
    except pathguide.PathguideError as e:
        raise _fail("cannot train the guiding", str(e), d, remote.folder) from None
    with open(path, "rb") as f:
        blob = f.read()
    stats = dict(result.stats)
    stats["worker"] = _worker_name()
    return blob, stats


def _render_chunk_task(remote, scene_blob, cache_key, cache_blob, integrator, first, end, seed, threads, options):
    """Render samples ``[first, end)`` of every pixel; return the film's bytes and timings."""
    start = time.time()
    d, scene = _scene(remote, scene_blob)
    loaded = time.time()
    cache = _cache_file(cache_key, cache_blob)
    try:
        film, stats = _native._render_chunk(
            scene, integrator, first, end - first, seed=seed, threads=threads, load_guiding=cache, **options
        )
    except pathguide.PathguideError as e:
        message = str(e)
        if cache:
            message = message.replace(cache, "<the guiding cache>")
        raise _fail(f"cannot render samples {first}..{end}", message, d, remote.folder) from None
    stats["chunk"] = (first, end)
    stats["worker"] = _worker_name()
    stats["node"] = _node_id()
    stats["pid"] = os.getpid()
    stats["task_start"] = start
    stats["task_end"] = time.time()
    stats["seconds_scene"] = loaded - start
    return film, stats


def _node_id():
    try:
        import ray

        return ray.get_runtime_context().get_node_id()
    except Exception:
        return None


# ---------------------------------------------------------------------------------------------
# Caller side.


def _pack(folder):
    """The folder's files as an uncompressed tar archive (meshes and EXRs compress poorly)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:") as tar:
        for root, dirs, files in os.walk(folder):
            dirs.sort()
            for name in sorted(files):
                path = os.path.join(root, name)
                tar.add(path, arcname=os.path.relpath(path, folder), recursive=False)
    return buf.getvalue()


class _Bar:
    """A progress bar over the chunks on stderr."""

    def __init__(self, total, enabled):
        self.total, self.enabled, self.done = total, enabled, 0

    def update(self, done):
        self.done = done
        if self.enabled:
            width = 30
            filled = width * done // max(self.total, 1)
            sys.stderr.write(f"\rpathguide.distributed [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} chunks")
            sys.stderr.flush()

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _connect(address, num_cpus):
    import ray

    if ray.is_initialized():
        return "connected"
    address = address or os.environ.get("RAY_ADDRESS") or None
    kwargs = dict(ignore_reinit_error=True, log_to_driver=False)
    if address:
        ray.init(address=address, **kwargs)
        return address
    ray.init(num_cpus=num_cpus, include_dashboard=False, **kwargs)
    return "local"


def _cause(e):
    """The exception a Ray task raised (its ``cause``), else ``e``."""
    import ray

    if isinstance(e, ray.exceptions.RayTaskError) and getattr(e, "cause", None) is not None:
        return e.cause
    return e


def _check_error(errors, nodes, cache):
    """One error for the failures of the per-node checks."""
    messages = sorted({str(e) for e in errors})
    details = {getattr(e, "detail", None) or str(e) for e in errors}
    if cache is not None and all("refuses the guiding cache" in m for m in messages) and len(messages) == nodes:
        head = f"the guiding cache {cache} was refused by every worker ({nodes} nodes)"
        return DistributedError(head + ":\n  " + "\n  ".join(messages))
    if len(details) == 1:
        # Every failing worker failed alike: one line, naming the first.
        more = len(errors) - 1
        alike = f" (and {more} more worker{'s' if more > 1 else ''} alike)" if more else ""
        first = sorted(errors, key=str)[0]
        return DistributedError(str(first) + alike, worker=getattr(first, "worker", None), detail=details.pop())
    return DistributedError("\n".join(messages))


def render(
    scene,
    integrator="product",
    spp=None,
    seed=0,
    chunks=None,
    address=None,
    load_guiding=None,
    save_guiding=None,
    cpus_per_task=1,
    train_spp=None,
    num_cpus=None,
    max_retries=3,
    timeout=None,
    progress=None,
    **options,
):
    """Render ``scene`` on a Ray cluster; the same result as :func:`pathguide.render`.

    Args:
        scene: a :class:`pathguide.Scene` (its file, ``defines`` and ``resolution`` are used) or
            the path of a scene file. The caller does not load it: the workers do.
        integrator: ``"path"``, ``"vorba"``, ``"product"`` or ``"guided"`` (``ppg`` learns while
            it renders and has no cache: refused).
        spp: samples per pixel (``None``: the scene's). No time budget: chunks need fixed passes.
        seed: the random seed.
        chunks: at most this many chunks of ``ceil(spp / chunks)`` samples per pixel (``None``:
            the local render's own passes, about 32). The image equals
            ``pathguide.render(..., chunks=chunks)`` bit for bit.
        address: the Ray cluster (``"host:port"``, ``"auto"``); ``None``: ``$RAY_ADDRESS``, else
            a local Ray instance is started (``num_cpus`` CPUs).
        load_guiding: render from this guiding cache instead of training.
        save_guiding: write the cache the render used (trained or loaded) to this file.
        cpus_per_task: CPUs a chunk reserves, and its render threads (a node with 64 cores runs
            64 chunks of 1 thread, or 1 of 64 with ``cpus_per_task=64``).
        train_spp: ``guided``: samples per pixel of its learning render (``None``: ``spp // 4``,
            at least 4).
        num_cpus: CPUs of a local Ray instance started here (``None``: all).
        max_retries: times Ray runs a chunk again whose worker died.
        timeout: seconds to wait for the whole render; then the tasks are cancelled and
            ``TimeoutError`` raised.
        progress: draw the progress bar (``None``: when stderr is a terminal).
        **options: integrator parameters, as for :func:`pathguide.render`.

    Returns:
        pathguide.RenderResult: image, variance, ``stats`` with the keys of
        :func:`pathguide.render` (``seconds_*`` are the caller's wall-clock phases; ``threads``
        the render threads of all chunks running at once) plus ``stats["distributed"]``: the
        cluster, the overheads (``seconds_pack``, ``seconds_put``, ``seconds_check``,
        ``seconds_merge``, ``scene_bytes``, ``cache_bytes``, ``film_bytes``) and per chunk its
        worker, node, pid, sample range and timings (``seconds_scene``: unpacking and loading
        the scene in that worker process, 0 when it was already there; ``seconds_training``:
        loading the cache; ``seconds_rendering``; ``seconds_queued``: submitted to started).

    Raises:
        DistributedError: a worker cannot load the scene or refuses the cache (naming the
            worker and the file), or a chunk failed; no image is returned.
        KeyboardInterrupt: on Ctrl-C; the Ray tasks are cancelled.
    """
    import ray

    started = time.time()
    name = integrator
    if name is None:
        raise ValueError("pathguide.distributed.render needs the integrator's name")
    entry = _REGISTRY.get(name)
    if entry is None:
        raise DistributedError(f"unknown integrator '{name}' (available: {', '.join(_REGISTRY)})")
    if entry["learns"] and not entry["cache"]:
        raise DistributedError(f"{name} learns while it renders and has no guiding cache: it cannot be distributed")
    if isinstance(scene, pathguide.Scene):
        scene_file, defines, resolution = scene.path, dict(scene.defines), scene.resolution
    else:
        scene_file, defines, resolution = os.fspath(scene), {}, None
    scene_file = os.path.abspath(scene_file)
    if not os.path.isfile(scene_file):
        raise DistributedError(f"{scene_file}: no such scene file")
    folder = os.path.dirname(scene_file)
    if cpus_per_task < 1:
        raise ValueError(f"cpus_per_task must be at least 1, got {cpus_per_task}")

    cluster = _connect(address, num_cpus)
    t = time.time()
    blob = _pack(folder)
    seconds_pack = time.time() - t
    key = hashlib.sha256(blob).hexdigest()
    t = time.time()
    scene_ref = ray.put(blob)
    seconds_put = time.time() - t
    remote = _Remote(key, folder, os.path.basename(scene_file), defines, resolution)

    cache_blob = None
    if load_guiding is not None:
        if name not in LEARNING:
            raise DistributedError(
                f"load_guiding needs an integrator with a guiding cache ({', '.join(LEARNING)}), not '{name}'"
            )
        with open(load_guiding, "rb") as f:
            cache_blob = f.read()

    check = ray.remote(num_cpus=0, max_retries=max_retries)(_check_task)
    train = ray.remote(num_cpus=cpus_per_task, max_retries=max_retries)(_train_task)
    chunk_task = ray.remote(num_cpus=cpus_per_task, max_retries=max_retries, retry_exceptions=False)(
        _render_chunk_task
    )
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    pending = []
    bar = None

    def wait_all(refs, what):
        """Results of `refs` in order; the first failure cancels the rest and raises."""
        nonlocal pending
        pending = list(refs)
        out, errors = {}, []
        deadline = None if timeout is None else started + timeout
        while len(out) + len(errors) < len(refs):
            left = [r for r in refs if r not in out and all(r is not e[0] for e in errors)]
            ready, _ = ray.wait(left, num_returns=1, timeout=0.2)
            if deadline is not None and time.time() > deadline:
                raise TimeoutError(f"pathguide.distributed: {what} took more than {timeout} s")
            for r in ready:
                try:
                    out[r] = ray.get(r)
                except Exception as e:  # the task's error, or the worker's death after retries
                    errors.append((r, _cause(e)))
            if errors and what != "the check":
                break
            if bar is not None and what == "the render":
                bar.update(len(out))
                on_done(out)
        if errors:
            return out, [e for _, e in errors]
        return out, []

    merged = _native._FilmSum()
    films = {}
    chunk_stats = {}
    submitted = {}
    order = []
    merge_seconds = [0.0]
    passes_log = []

    def on_done(out):
        for r, (film, st) in list(out.items()):
            k = order.index(r)
            if k not in chunk_stats:
                chunk_stats[k] = st
                films[k] = film
        t0 = time.time()
        while merged.merged in films:
            k = merged.merged
            merged.add(films.pop(k))
            passes_log.append((time.time() - started, chunk_stats[k]["chunk"][1]))
        merge_seconds[0] += time.time() - t0

    try:
        # 1. The scene (and a given cache) on every node.
        nodes = [n for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0]
        cache_key = hashlib.sha256(cache_blob).hexdigest() if cache_blob is not None else None
        cache_ref = ray.put(cache_blob) if cache_blob is not None else None
        t = time.time()
        refs = [
            check.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote(
                remote, scene_ref, cache_key, cache_ref, name, spp, chunks, options
            )
            for n in nodes
        ]
        out, errors = wait_all(refs, "the check")
        seconds_check = time.time() - t
        if errors:
            raise _check_error(errors, len(nodes), load_guiding)
        info = out[refs[0]]

        # 2. Train once, on one worker.
        training = None
        seconds_training = 0.0
        if cache_blob is None and name in LEARNING:
            t = time.time()
            total_spp = info["spp"]
            tspp = train_spp if train_spp is not None else max(4, total_spp // 4)
            ref = train.remote(remote, scene_ref, name, seed, cpus_per_task, tspp, options)
            out, errors = wait_all([ref], "the training")
            if errors:
                raise errors[0] if isinstance(errors[0], DistributedError) else DistributedError(str(errors[0]))
            cache_blob, training = out[ref]
            cache_key = hashlib.sha256(cache_blob).hexdigest()
            cache_ref = ray.put(cache_blob)
            seconds_training = time.time() - t
            passes = None
        else:
            passes = info["passes"]
        if passes is None:
            # The chunks of a render from the trained cache (computed where the scene is).
            ref = check.options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(nodes[0]["NodeID"], soft=False)
            ).remote(remote, scene_ref, cache_key, cache_ref, name, spp, chunks, options)
            out, errors = wait_all([ref], "the check")
            if errors:
                raise errors[0]
            passes = out[ref]["passes"]
        if save_guiding is not None and cache_blob is not None:
            tmp = f"{save_guiding}.partial"
            with open(tmp, "wb") as f:
                f.write(cache_blob)
            os.replace(tmp, save_guiding)

        # 3. The chunks.
        render_start = time.time()
        bar = _Bar(len(passes), sys.stderr.isatty() if progress is None else bool(progress))
        bar.update(0)
        # Cancellable from the first submission on (a Ctrl-C may come while submitting).
        pending = order
        for a, b in passes:
            r = chunk_task.remote(remote, scene_ref, cache_key, cache_ref, name, a, b, seed, cpus_per_task, options)
            order.append(r)
            submitted[r] = time.time()
        out, errors = wait_all(order, "the render")
        if errors:
            e = errors[0]
            raise e if isinstance(e, DistributedError) else DistributedError(f"a chunk failed: {e}")
        on_done(out)
        bar.close()
        bar = None
        if merged.merged != len(passes):
            raise DistributedError(f"internal error: {merged.merged} of {len(passes)} chunks merged")
        seconds_rendering = time.time() - render_start
    except BaseException:
        for r in pending:
            try:
                ray.cancel(r, force=True)
            except Exception:
                pass
        if bar is not None:
            bar.close()
        raise

    chunks_out = []
    for k, r in enumerate(order):
        st = chunk_stats[k]
        chunks_out.append(
            {
                "first": st["chunk"][0],
                "end": st["chunk"][1],
                "worker": st["worker"],
                "node": st["node"],
                "pid": st["pid"],
                "seconds_queued": max(0.0, st["task_start"] - submitted[r]),
                "seconds_task": st["task_end"] - st["task_start"],
                "seconds_scene": st["seconds_scene"],
                "seconds_training": st["seconds_training"],
                "seconds_rendering": st["seconds_rendering"],
            }
        )
    first = chunk_stats[0]
    total_spp = passes[-1][1]
    width, height = info["width"], info["height"]
    seconds_wall = time.time() - started
    nodes_used = sorted({c["node"] for c in chunks_out if c["node"]})
    stats = {
        "integrator": name,
        "scene": scene_file,
        "output": None,
        "width": width,
        "height": height,
        "spp": total_spp,
        "seed": seed,
        "threads": cpus_per_task * len({(c["node"], c["pid"]) for c in chunks_out}),
        "seconds_total": seconds_training + seconds_rendering,
        "seconds_training": seconds_training,
        "seconds_rendering": seconds_rendering,
        "seconds_loading": seconds_pack + seconds_put + seconds_check,
        "seconds_wall": seconds_wall,
        "paths_per_second": width * height * total_spp / seconds_rendering if seconds_rendering > 0 else 0.0,
        "guiding_memory_bytes": first["guiding_memory_bytes"],
        "cache_records": first["cache_records"],
        "training_passes": training["training_passes"] if training else 0,
        "image_mean": None,
        "nonfinite_samples": sum(s["nonfinite_samples"] for s in chunk_stats.values()),
        "passes": [{"seconds": s, "spp": n} for s, n in passes_log],
        # Roulette and splitting by the cache are refused (each chunk would learn its own).
        "paths_per_sample": None,
        "rays_per_sample": None,
        "rrs_learnt_share": None,
        "rrs_memory_bytes": None,
        "version": pathguide.__version__,
    }
    stats["distributed"] = {
        "cluster": cluster,
        "nodes": len(nodes),
        "nodes_used": len(nodes_used),
        "chunks": chunks_out,
        "cpus_per_task": cpus_per_task,
        "scene_bytes": len(blob),
        "cache_bytes": len(cache_blob) if cache_blob is not None else 0,
        "film_bytes": 24 + 56 * width * height,
        "seconds_pack": seconds_pack,
        "seconds_put": seconds_put,
        "seconds_check": seconds_check,
        "seconds_merge": merge_seconds[0],
        "training": training,
    }
    return merged.result(stats, total_spp)


def main(argv=None):
    """``python -m pathguide.distributed``: render a scene on a Ray cluster, write an EXR."""
    p = argparse.ArgumentParser(prog="python -m pathguide.distributed", description=main.__doc__)
    p.add_argument("scene")
    p.add_argument("--integrator", default="product")
    p.add_argument("--spp", type=int)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--chunks", type=int)
    p.add_argument("--ray", metavar="ADDRESS", nargs="?", const="auto", default=None,
                   help="the cluster (default: $RAY_ADDRESS, else a local Ray instance)")
    p.add_argument("--cpus-per-task", type=int, default=1)
    p.add_argument("--load-guiding")
    p.add_argument("--save-guiding")
    p.add_argument("--opt", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--stats", help="write the statistics as JSON")
    a = p.parse_args(argv)
    options = {}
    for kv in a.opt:
        k, sep, v = kv.partition("=")
        if not sep:
            p.error(f"--opt wants key=value, got '{kv}'")
        options[k] = v
    try:
        result = render(a.scene, integrator=a.integrator, spp=a.spp, seed=a.seed, chunks=a.chunks, address=a.ray,
                        load_guiding=a.load_guiding, save_guiding=a.save_guiding, cpus_per_task=a.cpus_per_task,
                        **options)
    except pathguide.PathguideError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    pathguide.write_exr(a.output, result.image)
    if a.stats:
        import json

        with open(a.stats, "w") as f:
            json.dump(result.stats, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
