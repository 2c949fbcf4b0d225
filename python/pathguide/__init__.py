"""pathguide: a CPU path-guiding renderer, from Python.

pathguide renders Mitsuba 3 scenes with unidirectional path tracing (``"path"``), the guided
integrators of Vorba et al. 2014 (``"vorba"``) and Herholz et al. 2016 (``"product"``), and
Practical Path Guiding (Müller et al. 2017, ``"ppg"``). This package calls the same Rust renderer
as the ``pathguide`` command line, with the same checks, messages and statistics.

Render and measure the error against a reference::

    import pathguide
    scene = pathguide.Scene("scenes/cbox/scene.xml", resolution=(128, 128))
    result = pathguide.render(scene, integrator="path", spp=64, seed=1)
    result.image            # (128, 128, 3) float32 numpy array
    result.stats["seconds_total"]
    pathguide.relmse(result.image, pathguide.read_exr("reference.exr"))
    # The reference's own noise removed, with its two independent halves:
    pathguide.relmse(result.image, "reference.exr", trimmed=True, halves=("reference-a.exr", "reference-b.exr"))

Train a guiding cache once, render from it many times::

    field = pathguide.train(scene, integrator="product", passes=5)
    field.save("cbox.pgc")
    pathguide.render(scene, integrator="product", spp=16, load_guiding="cbox.pgc")

Query the learnt distribution::

    pdfs = field.pdf(position, normal, directions)          # (N,) per steradian
    dirs, pdfs = field.sample(position, normal, 1000, seed=0)

Render across the machines of a Ray cluster (``pip install ray``; see ``docs/DISTRIBUTED.md``):
the guiding is trained once on a worker, the cache and the scene folder are shipped through Ray's
object store, disjoint sample ranges are rendered as Ray tasks and merged in the order a local
render sums its passes, so the image is the local one bit for bit::

    import pathguide.distributed
    result = pathguide.distributed.render(scene, integrator="product", spp=256, seed=1)
    local = pathguide.render(scene, integrator="product", spp=256, seed=1,
                             load_guiding="cache.pgc")   # the cache it used (save_guiding=)
    # render(..., chunks=N) sums N passes as distributed.render(..., chunks=N) merges N chunks.

Renders release the GIL and stop on Ctrl-C (``KeyboardInterrupt``). Errors of the renderer raise
:class:`PathguideError` with its one-line message naming the file and line.
"""

from ._native import (
    INTEGRATORS,
    RELMSE_DEFINITION,
    STATS_KEYS,
    Guiding,
    PathguideError,
    RenderResult,
    Scene,
    __version__,
    compare,
    integrators,
    read_exr,
    relmse,
    render,
    train,
    write_exr,
)

__all__ = [
    "INTEGRATORS",
    "RELMSE_DEFINITION",
    "STATS_KEYS",
    "Guiding",
    "PathguideError",
    "RenderResult",
    "Scene",
    "__version__",
    "compare",
    "integrators",
    "read_exr",
    "relmse",
    "render",
    "train",
    "write_exr",
]
