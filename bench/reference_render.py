#!/usr/bin/env python3
"""Render a scene's Mitsuba 3.9.1 reference in the format of scenes/*/reference.json.

    python3 bench/reference_render.py SCENE.xml --spp N [--chunks C] [--out DIR] [--threads T]

The image is rendered as `chunks` renders of spp / chunks samples each (variant llvm_ad_rgb,
path tracer at the scene's own integrator settings), with seeds 0, 1, 2, ...: the even seeds
make half a (DIR/reference-a.exr), the odd ones half b (reference-b.exr), so the two halves are
independent; DIR/reference.exr is their mean. DIR/reference.json records the sample counts, the
seeds, the times, the image mean, the half-vs-half relMSE = mean over pixels and channels of
(a-b)^2/(b^2+0.01), and two scalar_rgb sanity checks of the mean (a short render with seed
12345, then four runs with seeds 1000..1003 with their standard error and z-scores). It also
writes DIR/preview.png (the mean, sRGB, clipped). `chunks` must be even; spp is rounded down to a
multiple of it. Needs `bash bench/setup_mitsuba.sh` (mitsuba 3.9.1, numpy, libLLVM 19).
"""
import argparse
import json
import os
import re
import sys
import time

LLVM_LIB = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"


def relmse(a, b):
    import numpy as np

    return float(np.mean((a - b) ** 2 / (b**2 + 0.01)))


def integrator_param(xml_text, name):
    """The scene's <integer name=NAME value=...> inside <integrator>, or None."""
    m = re.search(r"<integrator\b.*?</integrator>", xml_text, re.S)
    if not m:
        return None
    v = re.search(r'<integer\s+name="%s"\s+value="(-?\d+)"' % name, m.group(0))
    return int(v.group(1)) if v else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene")
    ap.add_argument("--spp", type=int, required=True, help="total samples per pixel (both halves)")
    ap.add_argument("--chunks", type=int, default=32, help="number of renders (even; seeds 0..chunks-1)")
    ap.add_argument("--out", default=None, help="output folder (default: the scene's folder)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--scalar-spp", type=int, default=8, help="samples of the first scalar_rgb check")
    ap.add_argument("--scalar-runs-spp", type=int, default=16, help="samples per run of the second check")
    args = ap.parse_args()
    if args.chunks < 2 or args.chunks % 2:
        sys.exit("--chunks must be even and at least 2")
    chunk_spp = args.spp // args.chunks
    if chunk_spp < 1:
        sys.exit("--spp must be at least --chunks")
    out = args.out or os.path.dirname(os.path.abspath(args.scene))
    os.makedirs(out, exist_ok=True)

    if "llvm" in args.variant and "DRJIT_LIBLLVM_PATH" not in os.environ and os.path.exists(LLVM_LIB):
        os.environ["DRJIT_LIBLLVM_PATH"] = LLVM_LIB
    import drjit as dr
    import mitsuba as mi
    import numpy as np

    dr.set_thread_count(args.threads)
    wall0 = time.time()
    xml_text = open(args.scene).read()

    def render(variant, spp, seed):
        mi.set_variant(variant)
        scene = mi.load_file(args.scene, **({"spp": spp} if "$spp" in xml_text else {}))
        t0 = time.time()
        img = mi.render(scene, spp=spp, seed=seed)
        img = np.array(img, dtype=np.float64)[..., :3]
        return img, time.time() - t0

    halves = [None, None]
    render_time = 0.0
    for seed in range(args.chunks):
        img, t = render(args.variant, chunk_spp, seed)
        render_time += t
        h = seed % 2
        halves[h] = img if halves[h] is None else halves[h] + img
        print(f"chunk {seed + 1}/{args.chunks}: {chunk_spp} spp in {t:.1f} s", flush=True)
    n_half = args.chunks // 2
    a, b = halves[0] / n_half, halves[1] / n_half
    mean = 0.5 * (a + b)

    def write(name, img):
        mi.set_variant("scalar_rgb")
        mi.Bitmap(img.astype(np.float32), pixel_format=mi.Bitmap.PixelFormat.RGB).write(os.path.join(out, name))

    write("reference-a.exr", a)
    write("reference-b.exr", b)
    write("reference.exr", mean)
    srgb = np.where(mean <= 0.0031308, 12.92 * mean, 1.055 * np.power(np.maximum(mean, 0), 1 / 2.4) - 0.055)
    png = (np.clip(srgb, 0, 1) * 255 + 0.5).astype(np.uint8)
    mi.Bitmap(png, pixel_format=mi.Bitmap.PixelFormat.RGB).write(os.path.join(out, "preview.png"))
    image_mean = mean.reshape(-1, 3).mean(0)

    # Sanity checks of the mean with the scalar variant (another code path of Mitsuba).
    s_img, s_time = render("scalar_rgb", args.scalar_spp, 12345)
    s_mean = s_img.reshape(-1, 3).mean(0)
    seeds2 = [1000, 1001, 1002, 1003]
    runs = []
    t2 = 0.0
    for s in seeds2:
        img, t = render("scalar_rgb", args.scalar_runs_spp, s)
        runs.append(img.reshape(-1, 3).mean(0))
        t2 += t
    runs = np.array(runs)
    m2 = runs.mean(0)
    se2 = runs.std(0, ddof=1) / np.sqrt(len(seeds2))

    height, width = mean.shape[:2]
    rec = {
        "spp": chunk_spp * args.chunks,
        "spp_per_half": chunk_spp * n_half,
        "chunk_spp": chunk_spp,
        "chunks": args.chunks,
        "seeds_a": list(range(0, args.chunks, 2)),
        "seeds_b": list(range(1, args.chunks, 2)),
        "max_depth": integrator_param(xml_text, "max_depth"),
        "rr_depth": integrator_param(xml_text, "rr_depth"),
        "width": width,
        "height": height,
        "variant": args.variant,
        "mitsuba_version": mi.__version__,
        "drjit_version": dr.__version__,
        "threads": args.threads,
        "wall_time_s": round(time.time() - wall0, 1),
        "render_time_s": round(render_time, 1),
        "image_mean_rgb": image_mean.tolist(),
        "relmse_a_vs_b": relmse(a, b),
        "relmse_formula": "mean over pixels and channels of (a-b)^2/(b^2+0.01)",
        "nonfinite_pixels": int((~np.isfinite(mean)).any(axis=2).sum()),
        "max_pixel": float(mean.max()),
        "scalar_check": {
            "variant": "scalar_rgb",
            "spp": args.scalar_spp,
            "seed": 12345,
            "time_s": round(s_time, 1),
            "image_mean_rgb": s_mean.tolist(),
            "rel_diff_of_means": (s_mean / image_mean - 1).tolist(),
        },
        "scalar_check2": {
            "variant": "scalar_rgb",
            "spp_per_run": args.scalar_runs_spp,
            "runs": len(seeds2),
            "seeds": seeds2,
            "time_s": round(t2, 1),
            "image_mean_rgb": m2.tolist(),
            "std_error_rgb": se2.tolist(),
            "rel_diff_of_means": (m2 / image_mean - 1).tolist(),
            "z_scores": ((m2 - image_mean) / se2).tolist(),
        },
    }
    with open(os.path.join(out, "reference.json"), "w") as fh:
        json.dump(rec, fh, indent=1)
        fh.write("\n")
    print(json.dumps({k: rec[k] for k in ("spp", "render_time_s", "relmse_a_vs_b", "image_mean_rgb", "max_pixel")}))


if __name__ == "__main__":
    main()
