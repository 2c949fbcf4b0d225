#!/usr/bin/env python3
"""Equal-time comparison of pathguide's integrators (`path`, `vorba`, `product`).

For every scene, budget and integrator this script runs, one render after another (never in
parallel: equal wall-clock budgets need a quiet machine),

    pathguide render SCENE.xml --integrator NAME --time BUDGET --threads T --seed S \\
        -o OUT/<scene>/<integrator>-<budget>s.exr --stats OUT/<scene>/<integrator>-<budget>s.json \\
        --quiet [--opt key=value ...]

(the budget is wall-clock time, guiding training included), then

    pathguide compare OUT.exr <scene>/reference.exr --json

for relMSE and trimmed relMSE. The raw table is saved as OUT/results.json after every run, and a
report with one table per scene, speed-ups against `path` at the same budget and an automatic
evaluation of the project's goals is written to docs/RESULTS.md (`--results`). The "## Analysis"
section of an existing report is kept when the report is regenerated.

Standard library only; images are never read here (the renderer's `compare` does the metrics).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import re
import shlex
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT_BINARY = REPO / "target" / "release" / "pathguide"
DEFAULT_RESULTS = REPO / "docs" / "RESULTS.md"
DEFAULT_OUT = REPO / "out" / "equal-time"

BASELINE = "path"
GOAL_A_SCENES = ("cbox-glossy", "veach-mis")
GOAL_A_MIN_SPEEDUP = 2.0
GOAL_B_MAX_RATIO = 1.1
GOAL_C_MAX_BYTES = 10 * 10**6  # 10 MB, MB = 10^6 bytes

ANALYSIS_HEADING = "## Analysis"
ANALYSIS_PLACEHOLDER = "(written by hand after the run)"

RELMSE_DEFINITION = (
    "relMSE = mean over pixels and channels of (I−R)²/(R²+0.01), I the render and R the "
    "scene's `reference.exr`; *trimmed* relMSE is the same mean with the largest 0.1 % of the "
    "per-value errors dropped. Lower is better. Speed-up vs path = relMSE(path) / "
    "relMSE(method) at the same scene and budget (the factor by which the method's error is "
    "lower; for an unbiased estimator it is also the factor of time path would need to match it)."
)


# ----------------------------------------------------------------------------------------------
# Planning
# ----------------------------------------------------------------------------------------------


@dataclass
class Scene:
    """A scene to benchmark: its name (the folder's), scene file and reference image."""

    name: str
    xml: Path
    reference: Path


@dataclass
class Run:
    """One planned render: scene × integrator × budget, with its output paths."""

    scene: Scene
    integrator: str
    budget: float
    opts: list[str]
    out_dir: Path

    def output(self, ext: str) -> Path:
        """OUT/<scene>/<integrator>-<budget>s.<ext> (not with_suffix: budgets like 2.5 s)."""
        name = f"{self.integrator}-{fmt_budget(self.budget)}s.{ext}"
        return self.out_dir / self.scene.name / name

    @property
    def exr(self) -> Path:
        """The rendered image."""
        return self.output("exr")

    @property
    def png(self) -> Path:
        """The renderer's tone-mapped preview, written beside the EXR."""
        return self.output("png")

    @property
    def stats(self) -> Path:
        """The renderer's statistics JSON."""
        return self.output("json")

    @property
    def log(self) -> Path:
        """The render's stderr, kept for failures."""
        return self.output("log")

    @property
    def cmd_file(self) -> Path:
        """The exact render command, so that --resume can tell a run with other settings."""
        return self.output("cmd.json")

    def render_command(self, binary: Path, threads: int, seed: int) -> list[str]:
        """The `pathguide render` command line of this run."""
        cmd = [
            str(binary), "render", str(self.scene.xml),
            "--integrator", self.integrator,
            "--time", fmt_budget(self.budget),
            "--threads", str(threads),
            "--seed", str(seed),
            "-o", str(self.exr),
            "--stats", str(self.stats),
            "--quiet",
        ]
        for opt in self.opts:
            cmd += ["--opt", opt]
        return cmd

    def is_done(self, command: list[str]) -> bool:
        """True if this run's stats and EXR exist (and, if recorded, with the same command)."""
        if not (self.stats.is_file() and self.exr.is_file()):
            return False
        if self.cmd_file.is_file():
            try:
                return json.loads(self.cmd_file.read_text()) == command
            except (OSError, ValueError):
                return False
        return True


def fmt_budget(budget: float) -> str:
    """A budget in seconds as written in file names and commands: 60, 2.5."""
    return str(int(budget)) if float(budget).is_integer() else repr(float(budget))


def scene_from_dir(d: Path) -> Scene | None:
    """The scene in folder d, or None (with a message) if it lacks scene.xml or reference.exr."""
    xml, ref = d / "scene.xml", d / "reference.exr"
    missing = [p.name for p in (xml, ref) if not p.is_file()]
    if missing:
        print(f"skipping {d}: no {' or '.join(missing)}", file=sys.stderr, flush=True)
        return None
    return Scene(d.name, xml.resolve(), ref.resolve())


def default_scene_roots() -> list[Path]:
    """../shared/scenes beside the repository, else the repository's own scenes/."""
    shared = REPO.parent / "shared" / "scenes"
    return [shared if shared.is_dir() else REPO / "scenes"]


def collect_scenes(args_scenes: list[str] | None) -> list[Scene]:
    """Resolve --scenes entries: a scene folder, a folder of scene folders, or a scene XML.

    A scene XML's reference is reference.exr beside it and its name is its folder's name.
    """
    roots = [Path(s) for s in args_scenes] if args_scenes else default_scene_roots()
    scenes: list[Scene] = []
    for root in roots:
        if root.is_file():
            ref = root.parent / "reference.exr"
            if not ref.is_file():
                print(f"skipping {root}: no reference.exr beside it", file=sys.stderr)
                continue
            scenes.append(Scene(root.resolve().parent.name, root.resolve(), ref.resolve()))
        elif (root / "scene.xml").is_file():
            s = scene_from_dir(root)
            if s:
                scenes.append(s)
        elif root.is_dir():
            for d in sorted(p for p in root.iterdir() if p.is_dir()):
                s = scene_from_dir(d)
                if s:
                    scenes.append(s)
        else:
            print(f"skipping {root}: no such file or folder", file=sys.stderr)
    names = [s.name for s in scenes]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        sys.exit(f"error: several scenes are named {', '.join(dupes)} (outputs would collide)")
    return scenes


def parse_opts(raw: list[str], integrators: list[str]) -> dict[str, list[str]]:
    """Parse --opt integrator:key=value entries into {integrator: ['key=value', ...]}."""
    opts: dict[str, list[str]] = {name: [] for name in integrators}
    for item in raw:
        m = re.fullmatch(r"([^:=\s]+):([^=\s]+=.*)", item)
        if not m:
            sys.exit(f"error: --opt {item!r} is not of the form integrator:key=value")
        name, kv = m.groups()
        if name not in opts:
            print(f"note: --opt {item!r} names an integrator that is not run", file=sys.stderr)
            continue
        opts[name].append(kv)
    return opts


def plan_runs(scenes, integrators, budgets, opts, out_dir) -> list[Run]:
    """All runs, shortest budget first (an interrupted benchmark then has whole comparisons)."""
    return [
        Run(scene, name, budget, opts.get(name, []), out_dir)
        for budget in budgets
        for scene in scenes
        for name in integrators
    ]


# ----------------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------------


def ensure_binary(binary: Path, build: bool) -> None:
    """Build the renderer with cargo if the binary is missing (unless --no-build)."""
    if binary.is_file():
        return
    if not build:
        sys.exit(f"error: {binary} does not exist (and --no-build was given)")
    print(f"{binary} is missing: cargo build --release -p pathguide", flush=True)
    subprocess.run(["cargo", "build", "--release", "-p", "pathguide"], cwd=REPO, check=True)
    if not binary.is_file():
        sys.exit(f"error: the build did not produce {binary}")


def last_line(text: str) -> str:
    """The last non-empty line of text (a failed command's error message)."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else ""


def compare(binary: Path, exr: Path, reference: Path) -> dict:
    """`pathguide compare EXR REF --json` → its JSON; raises RuntimeError on failure."""
    proc = subprocess.run(
        [str(binary), "compare", str(exr), str(reference), "--json"],
        capture_output=True, text=True,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"compare failed: {last_line(proc.stderr) or proc.returncode}")
    return json.loads(proc.stdout)


def base_row(run: Run) -> dict:
    """The identifying fields of a result row."""
    return {
        "scene": run.scene.name,
        "integrator": run.integrator,
        "budget": run.budget,
        "opts": run.opts,
        "exr": str(run.exr),
        "stats_file": str(run.stats),
    }


def row_from_outputs(run: Run, binary: Path, row: dict) -> dict:
    """Fill row with the stats JSON and the comparison with the reference."""
    stats = json.loads(run.stats.read_text())
    cmp = compare(binary, run.exr, run.scene.reference)
    row.update(
        ok=True,
        error=None,
        spp=stats.get("spp"),
        seconds_total=stats.get("seconds_total"),
        seconds_training=stats.get("seconds_training"),
        seconds_rendering=stats.get("seconds_rendering"),
        seconds_wall=stats.get("seconds_wall"),
        guiding_memory_bytes=stats.get("guiding_memory_bytes"),
        cache_records=stats.get("cache_records"),
        nonfinite_samples=stats.get("nonfinite_samples"),
        passes=len(stats.get("passes") or []),
        relmse=cmp.get("relmse"),
        relmse_trimmed=cmp.get("relmse_trimmed"),
    )
    return row


def execute(run: Run, binary: Path, threads: int, seed: int, resume: bool) -> dict:
    """Run (or, with --resume, reuse) one render and return its result row; never raises."""
    command = run.render_command(binary, threads, seed)
    row = base_row(run)
    row["command"] = command
    if resume and run.is_done(command):
        row["resumed"] = True
        try:
            return row_from_outputs(run, binary, row)
        except (OSError, ValueError, RuntimeError) as e:
            print(f"  cannot reuse the earlier outputs ({e}); rendering again", flush=True)
    row["resumed"] = False
    run.exr.parent.mkdir(parents=True, exist_ok=True)
    for stale in (run.exr, run.stats, run.png, run.cmd_file):
        stale.unlink(missing_ok=True)
    # Generous timeout: a budget that is not honoured is a failure, not a hang.
    timeout = 3 * run.budget + 300
    try:
        proc = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
        run.log.write_text(proc.stderr)
        if proc.returncode != 0:
            msg = last_line(proc.stderr) or f"exit status {proc.returncode}"
            return dict(row, ok=False, error=msg, returncode=proc.returncode)
        if not (run.stats.is_file() and run.exr.is_file()):
            return dict(row, ok=False, error="render exited 0 but wrote no EXR or stats")
        run.cmd_file.write_text(json.dumps(command))
        return row_from_outputs(run, binary, row)
    except subprocess.TimeoutExpired:
        return dict(row, ok=False, error=f"timed out after {timeout:.0f} s")
    except (OSError, ValueError, RuntimeError) as e:
        return dict(row, ok=False, error=str(e))


# ----------------------------------------------------------------------------------------------
# Machine information
# ----------------------------------------------------------------------------------------------


def nproc() -> int:
    """Processors available to this process (what `nproc` prints)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 0


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (or platform.processor())."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load_average() -> str:
    """The 1/5/15-minute load averages, as text."""
    try:
        return " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def binary_version(binary: Path) -> str:
    """`pathguide --version`, or a note if it cannot be run."""
    try:
        out = subprocess.run([str(binary), "--version"], capture_output=True, text=True)
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def git_head() -> str:
    """The repository's HEAD commit (short), with '+dirty' if the work tree has changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO,
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=REPO, capture_output=True, text=True).stdout.strip()
        return (head + ("+dirty" if dirty else "")) or "unknown"
    except OSError:
        return "unknown"


def machine_info(binary: Path) -> dict:
    """What the report says about the machine and the software."""
    return {
        "nproc": nproc(),
        "cpu_model": cpu_model(),
        "kernel": platform.release(),
        "load_average_at_start": load_average(),
        "binary": str(binary),
        "binary_version": binary_version(binary),
        "repo_commit": git_head(),
    }


# ----------------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------------


def save_results(path: Path, meta: dict, rows: list[dict]) -> None:
    """Write the raw table atomically (a crash mid-write keeps the previous file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps({"meta": meta, "runs": rows}, indent=2) + "\n")
    tmp.replace(path)


def index_rows(rows: list[dict]) -> dict[tuple, dict]:
    """{(scene, integrator, budget): row}."""
    return {(r["scene"], r["integrator"], r["budget"]): r for r in rows}


def ratio(num, den):
    """num / den, inf if den is 0 and num is not, None if either is missing."""
    if num is None or den is None:
        return None
    if den == 0:
        return math.inf if num > 0 else 1.0
    return num / den


def speedup(idx: dict, scene: str, integrator: str, budget: float, key: str):
    """relMSE(path) / relMSE(integrator) for one scene and budget, or None if not measured."""
    base, r = idx.get((scene, BASELINE, budget)), idx.get((scene, integrator, budget))
    if not (base and r and base.get("ok") and r.get("ok")):
        return None
    return ratio(base.get(key), r.get(key))


# ---- formatting ------------------------------------------------------------------------------

DASH = "—"


def f_sci(x) -> str:
    """3 significant digits in scientific notation."""
    return DASH if x is None else f"{x:.3e}"


def f_fixed(x, digits=2) -> str:
    """Fixed-point with `digits` decimals."""
    return DASH if x is None else f"{x:.{digits}f}"


def f_speed(x) -> str:
    """A speed-up factor: 2.50×."""
    if x is None:
        return DASH
    return "∞" if math.isinf(x) else f"{x:.2f}×"


def f_int(x) -> str:
    """An integer count."""
    return DASH if x is None else str(x)


def f_mb(b) -> str:
    """Bytes as MB (10^6 bytes)."""
    return DASH if b is None else f"{b / 1e6:.3f}"


def md_escape(text: str) -> str:
    """Make text safe inside a Markdown table cell or list item."""
    return text.replace("|", "\\|").replace("\n", " ")


# ---- report ----------------------------------------------------------------------------------


def scene_table(scene: str, rows: list[dict], idx: dict, budgets, integrators) -> list[str]:
    """The Markdown table of one scene (rows in budget, then integrator order)."""
    out = [
        f"### {scene}",
        "",
        "| integrator | budget (s) | wall (s) | spp | training (s) | relMSE | relMSE trimmed "
        "| speed-up vs path | speed-up vs path (trimmed) | guiding memory (MB) | cache records "
        "| nonfinite samples |",
        "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    failures = []
    for budget in budgets:
        for name in integrators:
            r = idx.get((scene, name, budget))
            if r is None:
                continue
            b = fmt_budget(budget)
            if not r.get("ok"):
                out.append(f"| {name} | {b} | {DASH} | FAILED | " + " | ".join([DASH] * 8) + " |")
                failures.append(f"- {name} at {b} s: `{md_escape(r.get('error') or '?')}`")
                continue
            cells = [
                name, b, f_fixed(r.get("seconds_wall")), f_int(r.get("spp")),
                f_fixed(r.get("seconds_training")), f_sci(r.get("relmse")),
                f_sci(r.get("relmse_trimmed")),
                f_speed(speedup(idx, scene, name, budget, "relmse")),
                f_speed(speedup(idx, scene, name, budget, "relmse_trimmed")),
                f_mb(r.get("guiding_memory_bytes")), f_int(r.get("cache_records")),
                f_int(r.get("nonfinite_samples")),
            ]
            out.append("| " + " | ".join(cells) + " |")
    if failures:
        out += ["", "Failed runs (last line of the renderer's stderr):", ""] + failures
    out.append("")
    return out


def verdict(ok: bool) -> str:
    """Bold PASS or MISS."""
    return "**PASS**" if ok else "**MISS**"


def goal_a(idx, budgets) -> list[str]:
    """(a) cbox-glossy, veach-mis: product's speed-up > vorba's, both ≥ 2× (trimmed first)."""
    lines, ok_by_key = [], {"relmse_trimmed": True, "relmse": True}
    for scene in GOAL_A_SCENES:
        for budget in budgets:
            parts = []
            for key, label in (("relmse_trimmed", "trimmed"), ("relmse", "plain")):
                sp = speedup(idx, scene, "product", budget, key)
                sv = speedup(idx, scene, "vorba", budget, key)
                if sp is None or sv is None:
                    ok, why = False, "not measured"
                else:
                    ok = sp > sv and sp >= GOAL_A_MIN_SPEEDUP and sv >= GOAL_A_MIN_SPEEDUP
                    why = f"product {f_speed(sp)}, vorba {f_speed(sv)}"
                ok_by_key[key] &= ok
                parts.append(f"{label}: {why} → {'PASS' if ok else 'MISS'}")
            lines.append(f"  - {scene}, {fmt_budget(budget)} s: " + "; ".join(parts))
    head = (
        f"- **(a)** On {' and '.join(GOAL_A_SCENES)}, product's speed-up over path is larger "
        f"than vorba's and both are ≥ {GOAL_A_MIN_SPEEDUP:g}× (at every budget): "
        f"{verdict(ok_by_key['relmse_trimmed'])} on trimmed relMSE (the criterion); plain "
        f"relMSE: {'PASS' if ok_by_key['relmse'] else 'MISS'}."
    )
    return [head] + lines


def goal_b(idx, scenes, budgets, integrators) -> list[str]:
    """(b) No guided integrator has relMSE above 1.1× path's on any scene (both metrics)."""
    guided = [n for n in integrators if n != BASELINE]
    lines = []
    verdicts = {}
    for key, label in (("relmse_trimmed", "trimmed relMSE"), ("relmse", "plain relMSE")):
        worst, offenders, missing = None, [], []
        for scene in scenes:
            for budget in budgets:
                for name in guided:
                    if (scene, name, budget) not in idx:
                        continue
                    sp = speedup(idx, scene, name, budget, key)
                    where = f"{name} on {scene} at {fmt_budget(budget)} s"
                    if sp is None:
                        missing.append(where)
                        continue
                    err_ratio = 1 / sp if sp else math.inf  # relMSE(method) / relMSE(path)
                    if worst is None or err_ratio > worst[0]:
                        worst = (err_ratio, where)
                    if err_ratio > GOAL_B_MAX_RATIO:
                        offenders.append(f"{where} ({err_ratio:.2f}×)")
        ok = worst is not None and not offenders and not missing
        verdicts[key] = ok
        if worst is None:
            detail = "not measured (no guided run with a path run beside it)"
        else:
            detail = f"worst relMSE(method)/relMSE(path) = {worst[0]:.2f}× ({worst[1]})"
        if offenders:
            detail += "; above the limit: " + ", ".join(offenders)
        if missing:
            detail += "; not measured: " + ", ".join(missing)
        lines.append(f"  - {label}: {detail} → {'PASS' if ok else 'MISS'}")
    head = (
        f"- **(b)** On no scene does a guided integrator ({', '.join(guided) or 'none run'}) "
        f"have a relMSE more than {GOAL_B_MAX_RATIO:g}× path's: trimmed relMSE "
        f"{verdict(verdicts['relmse_trimmed'])}, plain relMSE {verdict(verdicts['relmse'])}."
    )
    return [head] + lines


def goal_c(idx, scenes, budgets, integrators) -> list[str]:
    """(c) Guiding memory below 10 MB on every scene (every run)."""
    lines, ok, any_measured = [], True, False
    for scene in scenes:
        mems, missing = [], []
        for budget in budgets:
            for name in integrators:
                r = idx.get((scene, name, budget))
                if r is None:
                    continue
                m = r.get("guiding_memory_bytes") if r.get("ok") else None
                if m is None:
                    missing.append(f"{name} at {fmt_budget(budget)} s")
                else:
                    mems.append((m, name, budget))
        if not mems and not missing:
            continue
        scene_ok = bool(mems) and not missing and max(mems)[0] < GOAL_C_MAX_BYTES
        ok &= scene_ok
        any_measured |= bool(mems)
        detail = DASH
        if mems:
            m, name, budget = max(mems)
            detail = f"max {m / 1e6:.3f} MB ({name}, {fmt_budget(budget)} s)"
        if missing:
            detail += "; not measured: " + ", ".join(missing)
        lines.append(f"  - {scene}: {detail} → {'PASS' if scene_ok else 'MISS'}")
    ok &= any_measured
    head = (
        f"- **(c)** Guiding memory < {GOAL_C_MAX_BYTES / 1e6:g} MB (10⁶ bytes) on every scene: "
        f"{verdict(ok)}."
    )
    return [head] + lines


def existing_analysis(path: Path) -> str | None:
    """The body of the '## Analysis' section of an existing report, or None."""
    if not path.is_file():
        return None
    text = path.read_text()
    m = re.search(r"^## Analysis[ \t]*\n(.*?)(?=^## |\Z)", text, flags=re.M | re.S)
    if not m:
        return None
    body = m.group(1).strip("\n")
    return body if body.strip() else None


def write_report(path: Path, meta: dict, rows: list[dict], scenes, budgets, integrators) -> None:
    """Write docs/RESULTS.md (keeping an existing Analysis section's text)."""
    idx = index_rows(rows)
    analysis = existing_analysis(path) or ANALYSIS_PLACEHOLDER
    m = meta["machine"]
    resumed = sum(1 for r in rows if r.get("resumed"))
    failed = sum(1 for r in rows if not r.get("ok"))
    opts = meta["opts"]
    opt_text = "; ".join(f"{k}: {', '.join(v)}" for k, v in opts.items() if v) or "none"
    lines = [
        "# Equal-time results: path vs guided integrators",
        "",
        "Generated by `bench/equal_time.py`; regenerate with the command below (the *Analysis* "
        "section at the end is written by hand and kept when the file is regenerated).",
        "",
        "```sh",
        meta["command"],
        "```",
        "",
        f"- date: {meta['finished']} (started {meta['started']})",
        f"- machine: `nproc` = {m['nproc']}, CPU {m['cpu_model']}, Linux {m['kernel']}, "
        f"load average at start {m['load_average_at_start']}, at end "
        f"{m.get('load_average_at_end', '?')}",
        f"- renderer: `{m['binary']}` ({m['binary_version']}), repository at {m['repo_commit']}",
        f"- settings: {meta['threads']} threads, seed {meta['seed']}, budgets "
        f"{', '.join(fmt_budget(b) + ' s' for b in budgets)} of wall-clock time per render "
        f"(training included), renders run one after another; integrator options: {opt_text}",
        f"- runs: {len(rows)} ({failed} failed"
        + (f", {resumed} reused from an earlier invocation with `--resume`" if resumed else "")
        + ")",
        "",
        f"**Metric.** {RELMSE_DEFINITION}",
        "",
        "Columns: *wall* is the render's wall-clock time (`seconds_wall`), *training* the part "
        "of the budget spent training the guiding cache, *guiding memory* the cache's size "
        "(MB = 10⁶ bytes), *cache records* its record count where the integrator reports one.",
        "",
        "## Results",
        "",
    ]
    for scene in scenes:
        if any(r["scene"] == scene for r in rows):
            lines += scene_table(scene, rows, idx, budgets, integrators)
    lines += [
        "## Goals",
        "",
        "Evaluated automatically from the tables above; a goal that could not be measured "
        "(integrator or scene not run, run failed) is a MISS.",
        "",
    ]
    lines += goal_a(idx, budgets)
    lines += goal_b(idx, scenes, budgets, integrators)
    lines += goal_c(idx, scenes, budgets, integrators)
    lines += ["", ANALYSIS_HEADING, "", analysis, ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


# ----------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------


def csv_list(text: str) -> list[str]:
    """Comma-separated list → non-empty items."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError("empty list")
    return items


def budget_list(text: str) -> list[float]:
    """Comma-separated positive seconds."""
    try:
        values = [float(x) for x in csv_list(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of seconds: {text!r}")
    if any(not (v > 0 and math.isfinite(v)) for v in values):
        raise argparse.ArgumentTypeError("budgets must be positive")
    return values


def parse_args(argv=None) -> argparse.Namespace:
    """The script's options."""
    p = argparse.ArgumentParser(
        description="Equal-time comparison of pathguide integrators against scene references; "
        "writes OUT/results.json and docs/RESULTS.md.",
    )
    p.add_argument("--scenes", nargs="+", metavar="DIR_OR_XML",
                   help="scene folders (with scene.xml and reference.exr), folders of such "
                   "folders, or scene XML files (default: every folder of ../shared/scenes "
                   "beside the repository, else the repository's scenes/)")
    p.add_argument("--integrators", type=csv_list, metavar="NAME,...",
                   default=["path", "vorba", "product"],
                   help="comma-separated integrators (default: path,vorba,product); speed-ups "
                   "need path")
    p.add_argument("--budgets", type=budget_list, metavar="SECONDS,...", default=[60.0, 240.0],
                   help="comma-separated wall-clock budgets in seconds, training included "
                   "(default: 60,240)")
    p.add_argument("--threads", type=int, metavar="T", default=2,
                   help="render threads (default: 2)")
    p.add_argument("--seed", type=int, metavar="S", default=0, help="render seed (default: 0)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                   help="folder for OUT/<scene>/<integrator>-<budget>s.{exr,png,json} and "
                   "results.json (default: out/equal-time in the repository)")
    p.add_argument("--results", type=Path, default=DEFAULT_RESULTS,
                   help="the Markdown report to write (default: docs/RESULTS.md)")
    p.add_argument("--binary", type=Path, default=DEFAULT_BINARY,
                   help="the pathguide binary (default: target/release/pathguide, built with "
                   "cargo if missing)")
    p.add_argument("--no-build", action="store_true",
                   help="do not run cargo build when the binary is missing")
    p.add_argument("--opt", action="append", default=[], metavar="INTEGRATOR:KEY=VALUE",
                   help="an integrator option passed as --opt KEY=VALUE to that integrator's "
                   "renders (repeatable)")
    p.add_argument("--resume", action="store_true",
                   help="skip runs whose stats and EXR already exist (re-measured with compare)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the planned runs and exit")
    args = p.parse_args(argv)
    if args.threads < 1:
        p.error("--threads must be at least 1")
    args.integrators = list(dict.fromkeys(args.integrators))
    args.budgets = sorted(set(args.budgets))
    return args


def interrupt(signum, frame):
    """Signal handler: turn SIGTERM into KeyboardInterrupt."""
    raise KeyboardInterrupt


def main(argv=None) -> int:
    """Plan, run, save and report; exit status 1 if any run failed."""
    args = parse_args(argv)
    binary = args.binary.resolve()
    out_dir = args.out.resolve()
    scenes = collect_scenes(args.scenes)
    if not scenes:
        print("error: no scenes to run", file=sys.stderr)
        return 2
    opts = parse_opts(args.opt, args.integrators)
    runs = plan_runs(scenes, args.integrators, args.budgets, opts, out_dir)
    if BASELINE not in args.integrators:
        print(f"note: {BASELINE} is not run, so there will be no speed-ups", file=sys.stderr)

    if args.dry_run:
        total = 0.0
        for i, run in enumerate(runs, 1):
            cmd = run.render_command(binary, args.threads, args.seed)
            skip = " (done: --resume skips it)" if args.resume and run.is_done(cmd) else ""
            if not skip:
                total += run.budget
            print(f"[{i}/{len(runs)}] {run.scene.name} {run.integrator} "
                  f"{fmt_budget(run.budget)}s{skip}\n    {shlex.join(cmd)}")
        print(f"{len(runs)} runs, about {total / 60:.1f} min of rendering")
        return 0

    ensure_binary(binary, build=not args.no_build)
    meta = {
        "command": "python3 " + shlex.join(sys.argv if argv is None else [__file__, *argv]),
        "cwd": os.getcwd(),
        "started": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "finished": None,
        "threads": args.threads,
        "seed": args.seed,
        "budgets": args.budgets,
        "integrators": args.integrators,
        "scenes": {s.name: str(s.xml) for s in scenes},
        "opts": opts,
        "machine": machine_info(binary),
    }
    results_json = out_dir / "results.json"
    rows: list[dict] = []
    # SIGTERM (kill, timeout) ends the benchmark like Ctrl-C: the render is killed, rows kept.
    signal.signal(signal.SIGTERM, interrupt)
    try:
        for i, run in enumerate(runs, 1):
            print(f"[{i}/{len(runs)}] {run.scene.name} {run.integrator} "
                  f"{fmt_budget(run.budget)}s ...", end=" ", flush=True)
            row = execute(run, binary, args.threads, args.seed, args.resume)
            rows.append(row)
            if row["ok"]:
                note = " (resumed)" if row.get("resumed") else ""
                print(f"spp={row['spp']} relMSE={f_sci(row['relmse'])} "
                      f"trimmed={f_sci(row['relmse_trimmed'])}{note}", flush=True)
            else:
                print(f"FAILED: {row['error']}", flush=True)
            save_results(results_json, meta, rows)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {len(rows)} runs saved in {results_json}; "
              "run again with --resume to go on", file=sys.stderr)
        return 130
    meta["finished"] = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    meta["machine"]["load_average_at_end"] = load_average()
    save_results(results_json, meta, rows)
    write_report(args.results, meta, rows, [s.name for s in scenes], args.budgets,
                 args.integrators)
    print(f"wrote {results_json} and {args.results}")
    return 1 if any(not r["ok"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
