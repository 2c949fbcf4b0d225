#!/usr/bin/env python3
"""Convergence of two integrators on a scene: relMSE against the scene's reference vs seconds.

Renders the scene with each integrator at a few wall-clock budgets (training included, as
``pathguide render --time``), measures relMSE = mean over pixels and channels of
(I−R)²/(R²+0.01) against the scene folder's ``reference.exr`` with ``pathguide.relmse``, both
plain (solid) and with the largest 0.1 % of per-value errors dropped (dashed: fireflies make the
plain mean unstable), and plots them against seconds on log-log axes. The guided integrators
train for a few seconds first, so budgets below about 5 s leave them few samples.

Example::

    pip install . matplotlib
    python examples/python/convergence.py scenes/cbox-glossy/scene.xml --times 5 10 20 40 --out cbox.png
"""

import argparse
import pathlib
import sys

import pathguide


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", type=pathlib.Path, help="Mitsuba 3 scene file (XML)")
    ap.add_argument("--reference", type=pathlib.Path,
                    help="reference OpenEXR (default: reference.exr beside the scene)")
    ap.add_argument("--integrators", nargs="+", default=["path", "product"],
                    help="integrators to compare (default: path product)")
    ap.add_argument("--times", nargs="+", type=float, default=[5.0, 10.0, 20.0, 40.0],
                    help="time budgets in seconds (default: 5 10 20 40)")
    ap.add_argument("--seed", type=int, default=0, help="random seed")
    ap.add_argument("--threads", type=int, help="worker threads (default: all cores)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("convergence.png"),
                    help="output PNG (default: convergence.png)")
    args = ap.parse_args(argv)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reference_path = args.reference or args.scene.parent / "reference.exr"
    reference = pathguide.read_exr(reference_path)
    height, width, _ = reference.shape
    scene = pathguide.Scene(args.scene, resolution=(width, height))

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for integrator in args.integrators:
        seconds, errors, trimmed = [], [], []
        for budget in args.times:
            result = pathguide.render(scene, integrator=integrator, time=budget, seed=args.seed,
                                      threads=args.threads)
            error = pathguide.relmse(result.image, reference)
            error_trimmed = pathguide.relmse(result.image, reference, trimmed=True)
            seconds.append(result.stats["seconds_total"])
            errors.append(error)
            trimmed.append(error_trimmed)
            print(f"{integrator:8s} {budget:8.2f} s budget: {result.spp:6d} spp in "
                  f"{result.stats['seconds_total']:7.2f} s, relMSE {error:.4e}, trimmed {error_trimmed:.4e}",
                  file=sys.stderr)
        line, = ax.loglog(seconds, errors, "o-", label=integrator)
        ax.loglog(seconds, trimmed, "o--", color=line.get_color(), label=f"{integrator}, trimmed 0.1 %")
    ax.set_xlabel("seconds (training included)")
    ax.set_ylabel("relMSE = mean (I−R)²/(R²+0.01)")
    ax.set_title(f"{args.scene.parent.name}: relMSE vs time ({width}x{height})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
