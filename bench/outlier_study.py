#!/usr/bin/env python3
"""Measure the outliers of the guided integrators against `path` on one scene (issue 12, item 7).

    python3 bench/outlier_study.py SCENE.xml [--reference REF.exr] [--pathguide BIN] [--out DIR]
        [--spp 32,64,256] [--seeds 1,2,3,4] [--fractions 0.2,0.5,0.8] [--integrator vorba]
        [--threads 2] [--opt key=value]...

Trains the guided integrator once (default training, `--save-guiding DIR/cache.pgc`), then for
every sample count, seed and BSDF fraction c renders from that frozen cache, and renders `path`
at the same sample counts and seeds. Every image is compared with `pathguide compare --json`
(plain and trimmed relMSE) and its brightest pixel value read (and the largest ratio of a pixel
to the reference's, over pixels whose reference exceeds 0.05). Prints one Markdown table: per
integrator and spp, the mean over seeds (and the range) of each figure, and the ratio of the
plain relMSE between consecutive sample counts; DIR/results.json keeps every run. Plain relMSE
of a heavy-tailed estimator varies a lot from seed to seed: compare means over several seeds.
Reads EXR with mitsuba (bash bench/setup_mitsuba.sh).
"""
import argparse
import json
import os
import subprocess
import sys


def load_exr(path):
    import mitsuba as mi
    import numpy as np

    mi.set_variant("scalar_rgb")
    return np.array(mi.Bitmap(path), dtype=np.float64)[..., :3]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene")
    ap.add_argument("--reference", default=None, help="default: reference.exr beside the scene")
    ap.add_argument("--pathguide", default="target/release/pathguide")
    ap.add_argument("--out", default="out/outliers")
    ap.add_argument("--spp", default="32,64,256")
    ap.add_argument("--seeds", default="1,2,3,4")
    ap.add_argument("--fractions", default="0.2,0.5,0.8")
    ap.add_argument("--integrator", default="vorba")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--opt", action="append", default=[], help="extra guided option key=value (repeatable)")
    args = ap.parse_args()
    import numpy as np

    ref_path = args.reference or os.path.join(os.path.dirname(args.scene), "reference.exr")
    ref = load_exr(ref_path)
    os.makedirs(args.out, exist_ok=True)
    spps = [int(s) for s in args.spp.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    fractions = [float(c) for c in args.fractions.split(",")]
    common = ["--threads", str(args.threads), "--quiet"]
    opts = [x for o in args.opt for x in ("--opt", o)]

    def run(cmd):
        print("+", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)

    cache = os.path.join(args.out, "cache.pgc")
    run([args.pathguide, "render", args.scene, "--integrator", args.integrator, "--spp", "1", "--save-guiding", cache,
         "-o", os.path.join(args.out, "training.exr")] + common + opts)

    configs = [("path", [])] + [
        (f"{args.integrator} c={c}", ["--integrator", args.integrator, "--load-guiding", cache, "--opt", f"bsdf_fraction={c}"] + opts)
        for c in fractions
    ]
    mask = ref.max(axis=2) > 0.05
    results = []
    for name, extra in configs:
        for spp in spps:
            for seed in seeds:
                tag = name.replace(" ", "_").replace("=", "")
                out = os.path.join(args.out, f"{tag}_{spp}_{seed}.exr")
                run([args.pathguide, "render", args.scene, "--spp", str(spp), "--seed", str(seed), "-o", out] + common + extra)
                cmp = json.loads(subprocess.run([args.pathguide, "compare", out, ref_path, "--json"], check=True,
                                                capture_output=True, text=True).stdout)
                img = load_exr(out)
                ratio = (img.max(axis=2)[mask] / ref.max(axis=2)[mask]).max()
                results.append({"config": name, "spp": spp, "seed": seed, "relmse": cmp["relmse"],
                                "relmse_trimmed": cmp["relmse_trimmed"], "max_pixel": float(img.max()),
                                "max_ratio_to_reference": float(ratio), "image": out})
                with open(os.path.join(args.out, "results.json"), "w") as fh:
                    json.dump({"scene": args.scene, "reference": ref_path, "reference_max_pixel": float(ref.max()),
                               "runs": results}, fh, indent=1)

    def fmt(vals):
        v = np.array(vals)
        return f"{v.mean():.3g} ({v.min():.3g}–{v.max():.3g})"

    print(f"\nreference {ref_path}: brightest pixel {ref.max():.3g}; means over seeds {seeds} (min–max)\n")
    print("| integrator | spp | relMSE | trimmed relMSE | brightest pixel | max pixel / reference | relMSE / previous spp |")
    print("|---|---|---|---|---|---|---|")
    for name, _ in configs:
        prev = None
        for spp in spps:
            rs = [r for r in results if r["config"] == name and r["spp"] == spp]
            m = np.mean([r["relmse"] for r in rs])
            fall = f"{m / prev:.2f}" if prev else ""
            prev = m
            print(f"| {name} | {spp} | {fmt([r['relmse'] for r in rs])} | {fmt([r['relmse_trimmed'] for r in rs])} | "
                  f"{fmt([r['max_pixel'] for r in rs])} | {fmt([r['max_ratio_to_reference'] for r in rs])} | {fall} |")


if __name__ == "__main__":
    sys.exit(main())
