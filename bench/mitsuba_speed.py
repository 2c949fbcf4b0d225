#!/usr/bin/env python3
"""Renderer throughput of pathguide's `path` integrator vs Mitsuba 3, side by side.

For every scene (default: cbox and veach-mis from the shared scene folder) this script renders
the same image, at the same resolution, samples per pixel, max_depth and thread count, with

  * pathguide:  `pathguide render SCENE.xml --integrator path --spp N --max-depth D
                 --resolution WxH --threads T --seed S -o OUT.exr --stats STATS.json --quiet`
                 (render time = `seconds_rendering` from the stats JSON: scene loading excluded);
  * Mitsuba 3:  for each variant (default `scalar_rgb` and `llvm_ad_rgb`), in this process:
                 `mi.load_file(scene)` once, then `mi.render(scene, integrator=path(max_depth=D),
                 spp=N, seed=..)` followed by `dr.eval` + `dr.sync_thread()`; only that call is
                 timed. One warm-up render precedes the timed ones (for llvm it absorbs the JIT
                 compilation, which happens during the first render; the kernel is then reused
                 from the cache, seeds being opaque), and the thread count is set with
                 `drjit.set_thread_count(T)` (Mitsuba 3.9 has no `mi.set_thread_count`; the
                 scalar variant's block renderer uses the same nanothread pool).

It prints paths per second (= width * height * spp / render seconds, median over --repeats) for
each renderer and the ratio pathguide / Mitsuba for each variant. It works without Mitsuba
(prints a note and reports pathguide only) and without a pathguide binary (reports Mitsuba only).

Our side uses the standard library only (numpy is used, when present, for Mitsuba image means).
Install the Mitsuba peer with bench/setup_mitsuba.sh. Results: docs/PERFORMANCE.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def default_scenes_dir() -> Path:
    """The repository's own scenes/ (copies of the shared scenes with their references)."""
    return REPO / "scenes"


DEFAULT_PATHGUIDE = REPO / "target" / "release" / "pathguide"
DEFAULT_LLVM = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
JIT_VARIANT_PREFIXES = ("llvm_", "cuda_")


# ----------------------------------------------------------------------------------------------
# Scene XML inspection (resolution and the names of the parameters that control it)
# ----------------------------------------------------------------------------------------------


class SceneInfo:
    """What the benchmark needs to know about a scene file."""

    def __init__(self, name: str, path: Path):
        self.name = name
        self.path = path
        root = ET.parse(path).getroot()
        self.defaults = {
            d.get("name"): d.get("value") for d in root.iter("default") if d.get("name")
        }
        # Film width/height: literal values or "$param" references to <default> entries.
        self.width_param = self.height_param = None
        width, height = 768, 576  # Mitsuba's hdrfilm defaults
        film = None
        for sensor in root.iter("sensor"):
            film = sensor.find("film")
            if film is not None:
                break
        if film is not None:
            for node in film.findall("integer"):
                key, raw = node.get("name"), node.get("value", "")
                if key not in ("width", "height"):
                    continue
                param = raw[1:] if raw.startswith("$") else None
                value = int(self.defaults[param]) if param else int(raw)
                if key == "width":
                    width, self.width_param = value, param
                else:
                    height, self.height_param = value, param
        self.width, self.height = width, height
        self.spp_param = None
        for node in root.iter("integer"):
            if node.get("name") == "sample_count" and node.get("value", "").startswith("$"):
                self.spp_param = node.get("value")[1:]
        # rr_depth of the scene's path integrator (Mitsuba's default is 5).
        self.rr_depth = 5
        integ = root.find("integrator")
        if integ is not None:
            for node in integ.findall("integer"):
                if node.get("name") == "rr_depth":
                    raw = node.get("value", "5")
                    raw = self.defaults.get(raw[1:], "5") if raw.startswith("$") else raw
                    self.rr_depth = int(raw)


# ----------------------------------------------------------------------------------------------
# pathguide
# ----------------------------------------------------------------------------------------------


def run_pathguide(binary: Path, scene: SceneInfo, width: int, height: int, args, tmpdir: Path):
    """Run pathguide --repeats times; returns a result dict (or one with an 'error')."""
    result = {
        "renderer": "pathguide",
        "variant": "path",
        "scene": scene.name,
        "width": width,
        "height": height,
        "spp": args.spp,
        "max_depth": args.max_depth,
        "threads": args.threads,
        "warmup_renders": 0,
        "runs": [],
    }
    for i in range(args.repeats):
        seed = args.seed + i
        out = tmpdir / f"pathguide-{scene.name}-{i}.exr"
        stats_path = tmpdir / f"pathguide-{scene.name}-{i}.json"
        cmd = [
            str(binary), "render", str(scene.path),
            "--integrator", "path",
            "--spp", str(args.spp),
            "--seed", str(seed),
            "--threads", str(args.threads),
            "--max-depth", str(args.max_depth),
            "--resolution", f"{width}x{height}",
            "-o", str(out),
            "--stats", str(stats_path),
            "--quiet",
        ]
        if i == 0:
            result["command"] = " ".join(cmd)
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
        except subprocess.TimeoutExpired:
            result["error"] = f"timed out after {args.timeout} s: {' '.join(cmd)}"
            return result
        wall = time.perf_counter() - t0
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            result["error"] = f"exit code {proc.returncode}: " + " | ".join(tail)
            return result
        try:
            stats = json.loads(stats_path.read_text())
            render_s = float(stats["seconds_rendering"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            result["error"] = f"cannot read seconds_rendering from {stats_path}: {e}"
            return result
        if not (render_s > 0 and math.isfinite(render_s)):
            result["error"] = f"seconds_rendering is {render_s!r} in {stats_path}"
            return result
        for key, want in (("spp", args.spp), ("threads", args.threads)):
            if key in stats and stats[key] != want:
                result.setdefault("warnings", []).append(
                    f"stats {key}={stats[key]} but {want} was requested")
        result["runs"].append({
            "seed": seed,
            "seconds_rendering": render_s,
            "seconds_total": stats.get("seconds_total"),
            "seconds_wall_process": wall,
            "cpu_seconds": cpu,  # whole process: includes start-up and scene loading
            "reported_paths_per_second": stats.get("paths_per_second"),
            "image_mean": stats.get("image_mean"),
            "nonfinite_samples": stats.get("nonfinite_samples"),
        })
        result["version"] = stats.get("version")
    finish(result, "seconds_rendering")
    return result


# ----------------------------------------------------------------------------------------------
# Mitsuba 3
# ----------------------------------------------------------------------------------------------


def import_mitsuba():
    """Returns (mi, dr, None) or (None, None, reason)."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ and os.path.exists(DEFAULT_LLVM):
        os.environ["DRJIT_LIBLLVM_PATH"] = DEFAULT_LLVM
    try:
        import drjit as dr  # noqa: F401
        import mitsuba as mi
    except Exception as e:  # ImportError, or a broken native library
        return None, None, f"{type(e).__name__}: {e}"
    return mi, dr, None


def image_stats(img):
    """(mean [r,g,b], non-finite value count) of a Mitsuba image, or (None, None) w/o numpy."""
    try:
        import numpy as np
    except ImportError:
        return None, None
    a = np.asarray(img, dtype=np.float64)
    a = a.reshape(-1, a.shape[-1])[:, :3]
    finite = np.isfinite(a)
    bad = int(a.size - finite.sum())
    mean = np.where(finite, a, 0.0).mean(axis=0)
    return [float(x) for x in mean], bad


def run_mitsuba(mi, dr, variant: str, scene: SceneInfo, width: int, height: int, args):
    """Render with one Mitsuba variant: 1 warm-up + --repeats timed renders."""
    result = {
        "renderer": "mitsuba",
        "variant": variant,
        "scene": scene.name,
        "width": width,
        "height": height,
        "spp": args.spp,
        "max_depth": args.max_depth,
        "rr_depth": scene.rr_depth,
        "threads": args.threads,
        "warmup_renders": 1,
        "runs": [],
    }
    try:
        mi.set_variant(variant)
        dr.set_thread_count(args.threads)
        result["threads_drjit"] = dr.thread_count()
        params = {}
        if (width, height) != (scene.width, scene.height):
            if not (scene.width_param and scene.height_param):
                raise RuntimeError(
                    "the scene's film size is not parameterised ($resx/$resy), "
                    "so --resolution cannot be applied to it")
        if scene.width_param:
            params[scene.width_param] = width
        if scene.height_param:
            params[scene.height_param] = height
        if scene.spp_param:
            params[scene.spp_param] = args.spp
        t0 = time.perf_counter()
        mscene = mi.load_file(str(scene.path), **params)
        result["seconds_load"] = time.perf_counter() - t0
        size = [int(x) for x in mscene.sensors()[0].film().size()]
        if size != [width, height]:
            raise RuntimeError(f"film size is {size}, expected {[width, height]}")
        integrator = mi.load_dict(
            {"type": "path", "max_depth": args.max_depth, "rr_depth": scene.rr_depth})

        def render(seed):
            t, c = time.perf_counter(), time.process_time()
            img = mi.render(mscene, integrator=integrator, spp=args.spp, seed=seed)
            dr.eval(img)
            dr.sync_thread()
            return img, time.perf_counter() - t, time.process_time() - c

        _, warm, _ = render(args.seed + 10_000)
        result["seconds_warmup"] = warm
        for i in range(args.repeats):
            seed = args.seed + i
            img, secs, cpu = render(seed)
            mean, bad = image_stats(img)
            result["runs"].append({
                "seed": seed, "seconds_render": secs, "cpu_seconds": cpu,
                "image_mean": mean, "nonfinite_values": bad,
            })
            del img
        del mscene, integrator
    except Exception as e:
        result["error"] = f"{type(e).__name__}: {e}"
        return result
    finish(result, "seconds_render")
    return result


# ----------------------------------------------------------------------------------------------
# Reporting
# ----------------------------------------------------------------------------------------------


def finish(result, key):
    """Median render time, paths per second and mean image mean over the runs."""
    times = [r[key] for r in result["runs"]]
    med = statistics.median(times)
    result["median_seconds"] = med
    result["min_seconds"] = min(times)
    result["max_seconds"] = max(times)
    paths = result["width"] * result["height"] * result["spp"]
    result["paths_per_second"] = paths / med
    cpus = [r["cpu_seconds"] for r in result["runs"] if r.get("cpu_seconds")]
    if cpus:
        result["median_cpu_seconds"] = statistics.median(cpus)
        result["paths_per_cpu_second"] = paths / result["median_cpu_seconds"]
    means = [r["image_mean"] for r in result["runs"] if r.get("image_mean")]
    if means:
        result["image_mean"] = [statistics.fmean(m[c] for m in means) for c in range(3)]


def label(r):
    if r["renderer"] == "pathguide":
        return "pathguide path"
    return f"mitsuba {r['variant']}" + ("*" if r["variant"].startswith(JIT_VARIANT_PREFIXES) else "")


def fmt_mean(m):
    return "-" if not m else "[" + ", ".join(f"{x:.4f}" for x in m) + "]"


def print_table(results, ratios):
    head = (f"{'scene':<11} {'resolution':<10} {'renderer':<23} {'median s':>9} "
            f"{'min..max s':>15} {'Mpaths/s':>9} {'pg/this':>8} {'Mpaths/cpu-s':>12}  image mean")
    print(head)
    print("-" * len(head))
    for r in results:
        res = f"{r['width']}x{r['height']}"
        if "error" in r:
            print(f"{r['scene']:<11} {res:<10} {label(r):<23} FAILED: {r['error']}")
            continue
        ratio = ratios.get((r["scene"], r["variant"])) if r["renderer"] == "mitsuba" else None
        spread = f"{r['min_seconds']:.3f}..{r['max_seconds']:.3f}"
        pcs = f"{r['paths_per_cpu_second'] / 1e6:.3f}" if "paths_per_cpu_second" in r else "-"
        print(f"{r['scene']:<11} {res:<10} {label(r):<23} {r['median_seconds']:>9.3f} "
              f"{spread:>15} {r['paths_per_second'] / 1e6:>9.3f} "
              f"{(f'{ratio:.3f}' if ratio else '-'):>8} {pcs:>12}  {fmt_mean(r.get('image_mean'))}")
        for w in r.get("warnings", []):
            print(f"{'':<11} warning: {w}")


def load_average():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def main(argv=None):
    p = argparse.ArgumentParser(
        description="Paths per second of pathguide's path integrator vs Mitsuba 3 "
                    "(same scenes, resolution, spp, max_depth and threads).")
    p.add_argument("--scenes", type=Path, default=None,
                   help="folder holding <name>/scene.xml (default: the repository scenes/ folder)")
    p.add_argument("--scene", action="append", dest="scene_names", metavar="NAME",
                   help="scene to run (repeatable; default: cbox and veach-mis)")
    p.add_argument("--spp", type=int, default=64, help="samples per pixel (default: 64)")
    p.add_argument("--max-depth", type=int, default=8, help="path max_depth (default: 8)")
    p.add_argument("--resolution", metavar="WxH",
                   help="image size for every scene (default: each scene's own)")
    p.add_argument("--repeats", type=int, default=3,
                   help="timed renders per renderer and scene; the median is reported (default: 3)")
    p.add_argument("--threads", type=int, default=2, help="render threads (default: 2)")
    p.add_argument("--seed", type=int, default=0, help="first seed; repeat i uses seed+i")
    p.add_argument("--variants", default="scalar_rgb,llvm_ad_rgb",
                   help="comma-separated Mitsuba variants (default: %(default)s); '' = none")
    p.add_argument("--pathguide", type=Path, default=DEFAULT_PATHGUIDE,
                   help="pathguide binary (default: %(default)s)")
    p.add_argument("--no-pathguide", action="store_true", help="measure Mitsuba only")
    p.add_argument("--timeout", type=float, default=900.0,
                   help="seconds allowed for one pathguide run (default: %(default)s)")
    p.add_argument("--json", type=Path, metavar="OUT", help="also write all results as JSON")
    args = p.parse_args(argv)
    if args.scenes is None:
        args.scenes = default_scenes_dir()

    if args.spp < 1 or args.max_depth < 1 or args.repeats < 1 or args.threads < 1:
        p.error("--spp, --max-depth, --repeats and --threads must be >= 1")
    override = None
    if args.resolution:
        try:
            w, h = (int(x) for x in args.resolution.lower().split("x"))
            if w < 1 or h < 1:
                raise ValueError
            override = (w, h)
        except ValueError:
            p.error(f"--resolution must look like 256x256, not {args.resolution!r}")
    names = args.scene_names or ["cbox", "veach-mis"]
    scenes = []
    for name in names:
        path = args.scenes / name / "scene.xml"
        if not path.is_file():
            p.error(f"scene file not found: {path} (use --scenes DIR)")
        try:
            scenes.append(SceneInfo(name, path))
        except (ET.ParseError, ValueError, KeyError) as e:
            p.error(f"cannot read the film size of {path}: {e}")
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]

    notes = []
    binary = None
    if args.no_pathguide:
        notes.append("pathguide skipped (--no-pathguide)")
    else:
        found = args.pathguide if args.pathguide.is_file() else shutil.which(str(args.pathguide))
        if found and os.access(found, os.X_OK):
            binary = Path(found)
        else:
            notes.append(f"pathguide binary not found at {args.pathguide} "
                         "(build it with `cargo build --release -p pathguide` or pass "
                         "--pathguide PATH): reporting Mitsuba only")
    mi = dr = None
    if variants:
        mi, dr, why = import_mitsuba()
        if mi is None:
            notes.append(f"Mitsuba 3 cannot be imported ({why}); install it with "
                         "bench/setup_mitsuba.sh. Reporting pathguide only.")
            variants = []
    for n in notes:
        print(f"note: {n}", file=sys.stderr)

    info = {
        "settings": {
            "scenes": [str(s.path) for s in scenes], "spp": args.spp,
            "max_depth": args.max_depth, "resolution": args.resolution or "scene default",
            "repeats": args.repeats, "threads": args.threads, "seed": args.seed,
            "variants": variants, "pathguide": str(binary) if binary else None,
        },
        "machine": {
            "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "load_average_start": load_average(),
        },
        "mitsuba_version": getattr(mi, "__version__", None) if mi else None,
        "drjit_version": getattr(dr, "__version__", None) if dr else None,
        "notes": notes,
    }
    print(f"settings: spp {args.spp}, max_depth {args.max_depth}, threads {args.threads}, "
          f"repeats {args.repeats} (median), resolution {args.resolution or 'scene default'}; "
          f"cpus {os.cpu_count()}, load average {fmt_load(info['machine']['load_average_start'])}"
          + (f"; mitsuba {info['mitsuba_version']}" if mi else ""), flush=True)

    results = []
    with tempfile.TemporaryDirectory(prefix="pathguide-bench-") as tmp:
        for scene in scenes:
            width, height = override or (scene.width, scene.height)
            if binary:
                print(f"  {scene.name}: pathguide ...", file=sys.stderr, flush=True)
                results.append(run_pathguide(binary, scene, width, height, args, Path(tmp)))
            for variant in variants:
                print(f"  {scene.name}: mitsuba {variant} ...", file=sys.stderr, flush=True)
                results.append(run_mitsuba(mi, dr, variant, scene, width, height, args))

    ratios = {}
    for scene in scenes:
        pg = next((r for r in results if r["scene"] == scene.name
                   and r["renderer"] == "pathguide" and "error" not in r), None)
        for r in results:
            if (pg and r["scene"] == scene.name and r["renderer"] == "mitsuba"
                    and "error" not in r):
                ratios[(scene.name, r["variant"])] = pg["paths_per_second"] / r["paths_per_second"]
                r["ratio_pathguide_over_this"] = ratios[(scene.name, r["variant"])]
                if pg.get("image_mean") and r.get("image_mean"):
                    lum = lambda m: sum(m) / 3  # noqa: E731
                    rel = lum(pg["image_mean"]) / max(lum(r["image_mean"]), 1e-12) - 1
                    r["image_mean_rel_diff_pathguide"] = rel
                    if abs(rel) > 0.1:
                        pg.setdefault("warnings", []).append(
                            f"image mean differs by {rel:+.1%} from mitsuba {r['variant']}: "
                            "is pathguide rendering the same thing?")
    info["machine"]["load_average_end"] = load_average()

    print()
    print_table(results, ratios)
    print()
    print("paths/s = width*height*spp / render seconds (median over repeats; scene loading "
          "excluded); pg/this = pathguide paths/s / this row's.")
    print("Mpaths/cpu-s = paths per CPU second summed over threads (less sensitive to a loaded "
          "machine; for pathguide the whole process, start-up and loading included).")
    if binary:
        print("pathguide: render seconds = seconds_rendering from its --stats JSON "
              "(a fresh process per repeat; seed+i).")
    if variants:
        print("mitsuba: render seconds = mi.render + dr.eval + dr.sync_thread only, after one "
              f"warm-up render; threads via drjit.set_thread_count({args.threads}).")
    if any(v.startswith(JIT_VARIANT_PREFIXES) for v in variants):
        print("* JIT variant: the first (warm-up) render includes the JIT compilation and is not "
              "reported; the timed renders reuse the compiled kernel.")
    for r in results:
        if "seconds_warmup" in r and r["variant"].startswith(JIT_VARIANT_PREFIXES):
            print(f"  {r['scene']} mitsuba {r['variant']}: warm-up render "
                  f"{r['seconds_warmup']:.3f} s (incl. JIT compile or Dr.Jit kernel-cache load), load_file {r['seconds_load']:.3f} s")
    print(f"load average at end: {fmt_load(info['machine']['load_average_end'])}")
    for n in notes:
        print(f"note: {n}")

    if args.json:
        info["results"] = results
        info["ratios_pathguide_over_mitsuba"] = {f"{s}/{v}": x for (s, v), x in ratios.items()}
        args.json.write_text(json.dumps(info, indent=2) + "\n")
        print(f"wrote {args.json}")
    ok = results and all("error" not in r for r in results)
    return 0 if ok else 1


def fmt_load(load):
    return "n/a" if not load else " ".join(f"{x:.2f}" for x in load)


if __name__ == "__main__":
    sys.exit(main())
