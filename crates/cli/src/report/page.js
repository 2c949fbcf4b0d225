// pathguide report page: builds the report from the inline JSON (no network, no file reads),
// then reports its own health in document.body.dataset.status (see the <head> script).
"use strict";
(function () {
  const R = window.pgReport;
  const DATA = JSON.parse(document.getElementById("bench-data").textContent);
  const SVGNS = "http://www.w3.org/2000/svg";
  const PALETTE = ["#9aa4b1", "#4ea1ff", "#ff8a50", "#5ad17a", "#e5c14d", "#c792ea", "#ff5c8a", "#3fd0c9"];
  const MIN_ZOOM = 0.25, MAX_ZOOM = 128;
  // Start-up view from the URL: index.html?mode=map&zoom=4&show=b (handy for screenshots).
  const PARAMS = new URLSearchParams(window.location.search);

  // ---- small helpers ---------------------------------------------------------------------

  /** An element with attributes/properties and children (strings become text nodes). */
  function el(tag, attrs, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === null || v === undefined || v === false) continue;
      if (k === "class") e.className = v;
      else if (k === "text") e.textContent = v;
      else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
      else e.setAttribute(k, v === true ? "" : v);
    }
    for (const c of children.flat()) if (c !== null && c !== undefined) e.append(c);
    return e;
  }
  function svg(tag, attrs, ...children) {
    const e = document.createElementNS(SVGNS, tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "text") e.textContent = v;
      else e.setAttribute(k, v);
    }
    for (const c of children.flat()) if (c !== null && c !== undefined) e.append(c);
    return e;
  }
  /** A relative path as a URL: every segment percent-encoded. */
  function url(path) {
    return path.split("/").map(encodeURIComponent).join("/");
  }
  const finite = (x) => typeof x === "number" && isFinite(x);
  /** 8.568e-05 (as the Markdown report writes it). */
  function sci(x) {
    if (!finite(x)) return "—";
    const [m, e] = x.toExponential(3).split("e");
    const n = Math.abs(parseInt(e, 10));
    return m + "e" + (e.startsWith("-") ? "-" : "+") + (n < 10 ? "0" : "") + n;
  }
  const fixed = (x, d) => (finite(x) ? x.toFixed(d) : "—");
  const speed = (x) => (finite(x) ? x.toFixed(2) + "×" : "—");
  const percent = (x) => (finite(x) ? (100 * x).toFixed(1) + " %" : "—");
  /** A relMSE cell: the value, or the words for a noise-corrected value ≤ 0. */
  const relText = (x) => (finite(x) && x <= 0 ? DATA.below_noise : sci(x));
  /** A scene's headline variant (first listed) and whether some corrected value is ≤ 0. */
  const headlineOf = (s) => s.variants[0];
  const belowNoise = (s) => s.runs.some((r) => [r.relmse_corrected, r.relmse_trimmed_corrected].some((x) => finite(x) && x <= 0));
  const mb = (b) => (b / 1e6).toFixed(3);
  function budgetText(meta) {
    const b = String(meta.budget);
    if (meta.mode === "time") return b + " s per render (equal time)";
    if (meta.mode === "spp") return b + " spp per render (equal samples)";
    return b + " (" + meta.mode + ")";
  }
  /** "**a** b" → [<strong>a</strong>, " b"]. */
  function emphasis(text) {
    return text.split("**").map((part, i) => (i % 2 ? el("strong", { text: part }) : part));
  }
  /** 1 → "1st", 99.9 → "99.9th". */
  function ordinal(x) {
    const t = String(x);
    if (/(^|[^1])1$/.test(t)) return t + "st";
    if (/(^|[^1])2$/.test(t)) return t + "nd";
    if (/(^|[^1])3$/.test(t)) return t + "rd";
    return t + "th";
  }
  function colourOf(name) {
    const i = DATA.meta.integrators.indexOf(name);
    return PALETTE[(i < 0 ? DATA.meta.integrators.length : i) % PALETTE.length];
  }
  function idOf(name, i) {
    return "scene-" + i + "-" + name.replace(/[^A-Za-z0-9_-]+/g, "-");
  }

  // ---- header ----------------------------------------------------------------------------

  function buildHeader() {
    const m = DATA.meta;
    const rows = [
      ["command", el("code", { class: "command", text: m.command })],
      ["version", m.version],
      ["machine", m.machine],
      ["date", m.finished + "  (started " + m.started + ")"],
      ["budget", budgetText(m)],
      ["settings", m.threads + (m.threads === 1 ? " thread" : " threads") + ", seed " + m.seed],
      ["integrators", m.integrators.join(", ")],
      ["relMSE", m.relmse_definition],
    ];
    const dl = el("dl", { class: "meta-grid" });
    for (const [k, v] of rows) dl.append(el("dt", { text: k }), el("dd", {}, v));
    document.getElementById("meta").append(
      el("h1", { text: "pathguide bench report" }),
      dl,
      el("div", { class: "help" },
        "Images: ", el("kbd", { text: "wheel" }), " zoom, ", el("kbd", { text: "drag" }), " pan, ",
        el("kbd", { text: "double-click" }), " fit (all views of a scene move together); ",
        el("kbd", { text: "space" }), " flips A/B, ", el("kbd", { text: "m" }), " images ↔ relMSE maps, ",
        el("kbd", { text: "f" }), " fit — for the scene under the mouse."));
    const nav = document.getElementById("nav");
    if (DATA.scenes.length > 1) {
      DATA.scenes.forEach((s, i) => nav.append(el("a", { href: "#" + idOf(s.name, i), text: s.name })));
    }
    document.getElementById("footer").textContent =
      "Generated by `pathguide report` (" + m.version + "). Images are PNGs tone-mapped at one exposure per scene; " +
      "the exposure slider rescales them in linear light (clipped highlights stay clipped).";
  }

  // ---- one scene -------------------------------------------------------------------------

  let activeScene = null;
  const scenes = [];

  /** The images of a scene: reference first, then the runs. */
  function itemsOf(s) {
    const items = [];
    if (s.reference_png) items.push({ label: "reference", png: s.reference_png, map: null, run: null });
    for (const r of s.runs) {
      const label = r.integrator + (r.opts.length ? " (" + r.opts.join(", ") + ")" : "");
      items.push({ label, png: r.png, map: r.relmse_png, run: r });
    }
    return items;
  }

  class SceneView {
    constructor(s, index) {
      this.s = s;
      this.index = index;
      this.items = itemsOf(s);
      this.zoom = Math.min(MAX_ZOOM, Math.max(MIN_ZOOM, parseFloat(PARAMS.get("zoom")) || 1));
      this.cx = s.width / 2;
      this.cy = s.height / 2;
      this.mode = PARAMS.get("mode") === "map" && s.map_range ? "map" : "image";
      this.ev = 0;
      // A: path (else the first run); B: the first other run (else the reference).
      this.a = this.items.findIndex((it) => it.run && it.run.integrator === "path");
      if (this.a < 0) this.a = this.items.findIndex((it) => it.run);
      if (this.a < 0) this.a = 0;
      this.b = this.items.findIndex((it, i) => i !== this.a && it.run);
      if (this.b < 0) this.b = 0;
      this.showB = PARAMS.get("show") === "b";
      this.hoverFlip = false;
      this.hovering = false;
      this.viewports = [];
      this.build();
    }

    filterId() {
      return "exposure-" + this.index;
    }

    /** A viewport holding, for each item listed, its image and (if any) its map. */
    viewport(itemIndices, extraClass) {
      const vp = el("div", { class: "vp " + (extraClass || "") });
      vp.style.aspectRatio = this.s.width + " / " + this.s.height;
      const layers = [];
      for (const i of itemIndices) {
        const it = this.items[i];
        const img = el("img", { src: url(it.png), alt: it.label, "data-kind": "image", draggable: "false" });
        layers.push({ item: i, kind: "image", img });
        vp.append(img);
        if (it.map) {
          const m = el("img", { src: url(it.map), alt: it.label + " relMSE", "data-kind": "map", draggable: "false" });
          layers.push({ item: i, kind: "map", img: m });
          vp.append(m);
        }
      }
      for (const l of layers) {
        l.img.style.width = this.s.width + "px";
        l.img.style.height = this.s.height + "px";
      }
      const v = { el: vp, layers, badge: null };
      this.viewports.push(v);
      this.bindGestures(vp);
      return v;
    }

    bindGestures(vp) {
      vp.addEventListener("wheel", (e) => {
        e.preventDefault();
        const rect = vp.getBoundingClientRect();
        const factor = Math.exp(-e.deltaY * (e.deltaMode === 1 ? 0.05 : 0.0015));
        this.zoomAt(factor, e.clientX - rect.left, e.clientY - rect.top, rect.width, rect.height);
      }, { passive: false });
      let drag = null;
      vp.addEventListener("pointerdown", (e) => {
        if (e.button !== 0) return;
        drag = { x: e.clientX, y: e.clientY, id: e.pointerId };
        try {
          vp.setPointerCapture(e.pointerId);
        } catch (_) {
          // Not an active pointer (synthetic events): dragging works without the capture.
        }
        vp.classList.add("dragging");
      });
      vp.addEventListener("pointermove", (e) => {
        if (!drag || e.pointerId !== drag.id) return;
        const s = this.scaleFor(vp.clientWidth);
        this.cx -= (e.clientX - drag.x) / s;
        this.cy -= (e.clientY - drag.y) / s;
        drag.x = e.clientX;
        drag.y = e.clientY;
        this.apply();
      });
      const end = (e) => {
        if (drag && e.pointerId === drag.id) {
          drag = null;
          vp.classList.remove("dragging");
        }
      };
      vp.addEventListener("pointerup", end);
      vp.addEventListener("pointercancel", end);
      vp.addEventListener("dblclick", () => this.fit());
    }

    /** Screen pixels per image pixel in a viewport `width` wide. */
    scaleFor(width) {
      return (width / this.s.width) * this.zoom;
    }

    zoomAt(factor, mx, my, w, h) {
      const s0 = this.scaleFor(w);
      const zoom = Math.min(MAX_ZOOM, Math.max(MIN_ZOOM, this.zoom * factor));
      const s1 = (w / this.s.width) * zoom;
      // Keep the image point under the cursor where it is.
      const px = this.cx + (mx - w / 2) / s0, py = this.cy + (my - h / 2) / s0;
      this.zoom = zoom;
      this.cx = px - (mx - w / 2) / s1;
      this.cy = py - (my - h / 2) / s1;
      this.apply();
    }

    zoomBy(factor) {
      const v = this.viewports[0].el;
      this.zoomAt(factor, v.clientWidth / 2, v.clientHeight / 2, v.clientWidth, v.clientHeight);
    }

    fit() {
      this.zoom = 1;
      this.cx = this.s.width / 2;
      this.cy = this.s.height / 2;
      this.apply();
    }

    /** One image pixel to one screen pixel in the A/B view. */
    actualSize() {
      const w = this.abView.el.clientWidth || this.s.width;
      this.zoom = this.s.width / w;
      this.apply();
    }

    /** Lay out every viewport from the shared view and show the right layers. */
    apply() {
      this.cx = Math.min(this.s.width, Math.max(0, this.cx));
      this.cy = Math.min(this.s.height, Math.max(0, this.cy));
      const shown = this.showB ? this.b : this.a;
      const filter = this.ev !== 0 ? "url(#" + this.filterId() + ")" : "none";
      for (const v of this.viewports) {
        const w = v.el.clientWidth, h = v.el.clientHeight;
        const s = this.scaleFor(w);
        const tx = w / 2 - this.cx * s, ty = h / 2 - this.cy * s;
        v.el.classList.toggle("pixelated", s > 1.01);
        const isAB = v === this.abView;
        for (const l of v.layers) {
          const it = this.items[l.item];
          const kind = this.mode === "map" && it.map ? "map" : "image";
          const visible = l.kind === kind && (!isAB || l.item === shown);
          l.img.classList.toggle("hidden", !visible);
          l.img.style.transform = "translate(" + tx + "px," + ty + "px) scale(" + s + ")";
          l.img.style.filter = l.kind === "image" ? filter : "none";
        }
      }
      const abItem = this.items[shown];
      this.abBadge.textContent = !abItem ? "no images" : (this.showB ? "B: " : "A: ") + abItem.label +
        (this.mode === "map" && !abItem.map ? " (image: no error map)" : this.mode === "map" ? " — relMSE map" : "");
      this.abBadge.className = "badge " + (this.showB ? "b" : "a");
      this.zoomReadout.textContent = Math.round(this.zoom * 100) + " %";
      this.cells.forEach((c, i) => {
        c.classList.toggle("is-a", i === this.a);
        c.classList.toggle("is-b", i === this.b);
      });
      this.modeButtons.image.classList.toggle("on", this.mode === "image");
      this.modeButtons.map.classList.toggle("on", this.mode === "map");
      this.flipButton.textContent = this.showB ? "showing B — flip to A" : "showing A — flip to B";
    }

    setMode(mode) {
      if (mode === "map" && !this.s.map_range) return;
      this.mode = mode;
      this.apply();
    }

    flip() {
      this.showB = !this.showB;
      this.apply();
    }

    setExposure(ev) {
      this.ev = ev;
      const k = Math.pow(2, ev);
      for (const f of this.expFuncs) f.setAttribute("slope", String(k));
      this.evReadout.textContent = (ev >= 0 ? "+" : "−") + Math.abs(ev).toFixed(1) + " EV";
      this.apply();
    }

    build() {
      const s = this.s;
      const sec = el("section", { class: "scene", id: idOf(s.name, this.index) });
      sec.addEventListener("pointerenter", () => setActive(this));
      this.section = sec;
      const exposureNote = s.exposure_ev !== 0 ? ", PNGs at " + (s.exposure_ev > 0 ? "+" : "") + s.exposure_ev + " EV" : "";
      sec.append(el("div", { class: "scene-head" },
        el("h2", { text: s.name }),
        el("span", { class: "dim mono", text: s.xml }),
        el("span", { class: "dim", text: s.width + "×" + s.height + " px" + exposureNote +
          (s.reference_png ? "" : " — no reference: no errors, no maps") })));

      // Exposure filter: a linear-light gain on the PNGs (SVG filters work in linearRGB).
      const funcs = ["feFuncR", "feFuncG", "feFuncB"].map((t) => svg(t, { type: "linear", slope: "1" }));
      this.expFuncs = funcs;
      const defs = svg("svg", { width: "0", height: "0", style: "position:absolute", "aria-hidden": "true" },
        svg("filter", { id: this.filterId(), "color-interpolation-filters": "linearRGB" },
          svg("feComponentTransfer", {}, funcs)));
      sec.append(defs);

      // Toolbar.
      this.modeButtons = {
        image: el("button", { text: "images", title: "tone-mapped images (m)", onclick: () => this.setMode("image") }),
        map: el("button", { text: "relMSE maps", title: "per-pixel relMSE, false colour (m)", disabled: !s.map_range,
          onclick: () => this.setMode("map") }),
      };
      this.zoomReadout = el("span", { class: "readout" });
      this.evReadout = el("span", { class: "readout", text: "+0.0 EV" });
      const slider = el("input", { type: "range", min: "-6", max: "6", step: "0.1", value: "0", title: "exposure (linear light)" });
      slider.addEventListener("input", () => this.setExposure(parseFloat(slider.value)));
      this.slider = slider;
      sec.append(el("div", { class: "toolbar" },
        el("div", { class: "group" }, el("span", { class: "label", text: "show" }), this.modeButtons.image, this.modeButtons.map),
        el("div", { class: "group" }, el("span", { class: "label", text: "zoom" }),
          el("button", { text: "−", title: "zoom out", onclick: () => this.zoomBy(1 / 1.5) }),
          el("button", { text: "+", title: "zoom in", onclick: () => this.zoomBy(1.5) }),
          el("button", { text: "fit", title: "fit (f, double-click)", onclick: () => this.fit() }),
          el("button", { text: "1:1", title: "one image pixel per screen pixel in the A/B view", onclick: () => this.actualSize() }),
          this.zoomReadout),
        el("div", { class: "group" }, el("span", { class: "label", text: "exposure" }), slider, this.evReadout,
          el("button", { text: "reset", onclick: () => { slider.value = "0"; this.setExposure(0); } }))));

      if (s.map_range) sec.append(this.colorbar());

      // All images side by side, reference first.
      const grid = el("div", { class: "grid" });
      this.cells = this.items.map((it, i) => {
        const v = this.viewport([i]);
        const num = [];
        if (it.run) {
          num.push(it.run.spp + " spp");
          // The headline metric (named in the cell's tooltip).
          const h = headlineOf(s);
          if (h) {
            const e = it.run["relmse" + h.suffix], sp = it.run["speedup" + h.suffix];
            if (finite(e)) num.push(relText(e));
            if (finite(sp)) num.push(speed(sp));
          }
        }
        const h = headlineOf(s);
        const cell = el("figure", { class: "cell", title: "click: show as A, shift-click: as B" +
          (it.run && h ? "; numbers: spp, " + h.name + ", its speed-up vs path" : "") },
          v.el,
          el("figcaption", {},
            el("span", { class: "name", title: it.label }, it.run ? el("span", { class: "dot", style: "background:" + colourOf(it.run.integrator) }) : null, it.label),
            el("span", { class: "num", text: num.join(" · ") })));
        cell.addEventListener("click", (e) => {
          if (e.detail > 1) return;
          if (e.shiftKey) this.b = i;
          else this.a = i;
          this.abA.value = String(this.a);
          this.abB.value = String(this.b);
          this.apply();
        });
        return cell;
      });
      grid.append(...this.cells);
      sec.append(grid);

      // A/B flip view and convergence plot.
      const options = (sel) => this.items.forEach((it, i) => sel.append(el("option", { value: String(i), text: it.label })));
      this.abA = el("select", { title: "image A" });
      this.abB = el("select", { title: "image B" });
      options(this.abA);
      options(this.abB);
      this.abA.value = String(this.a);
      this.abB.value = String(this.b);
      this.abA.addEventListener("change", () => { this.a = parseInt(this.abA.value, 10); this.showB = false; this.abA.blur(); this.apply(); });
      this.abB.addEventListener("change", () => { this.b = parseInt(this.abB.value, 10); this.showB = true; this.abB.blur(); this.apply(); });
      this.flipButton = el("button", { title: "flip (space)", onclick: (e) => { this.flip(); e.currentTarget.blur(); } });
      const hover = el("input", { type: "checkbox" });
      hover.addEventListener("change", () => { this.hoverFlip = hover.checked; hover.blur(); });
      this.abView = this.viewport(this.items.map((_, i) => i), "ab");
      this.abBadge = el("div", { class: "badge a" });
      this.abView.el.append(this.abBadge);
      this.abView.el.addEventListener("pointerenter", () => { if (this.hoverFlip) { this.showB = true; this.apply(); } });
      this.abView.el.addEventListener("pointerleave", () => { if (this.hoverFlip) { this.showB = false; this.apply(); } });
      const abPanel = el("div", { class: "panel" },
        el("h3", { text: "A/B flip" }),
        el("div", { class: "ab-controls" },
          el("span", { class: "tag-a", text: "A" }), this.abA,
          el("span", { class: "tag-b", text: "B" }), this.abB,
          this.flipButton,
          el("label", {}, hover, " hover shows B")),
        this.abView.el);
      // The plot shows one pair (solid and dashed trimmed): noise-corrected where the reference
      // has halves, else plain; a choice switches between them.
      const corrected = s.variants.some((v) => v.corrected);
      this.plotKind = corrected && PARAMS.get("plot") !== "plain" ? "corrected" : "plain";
      this.plotEl = this.plot();
      const plotHead = el("h3", { text: "convergence" });
      if (corrected) {
        const pick = el("select", { class: "plot-kind", title: "which relMSE the plot shows" },
          el("option", { value: "corrected", text: "noise-corrected" }),
          el("option", { value: "plain", text: "plain" }));
        pick.value = this.plotKind;
        pick.addEventListener("change", () => {
          this.plotKind = pick.value;
          const fresh = this.plot();
          this.plotEl.replaceWith(fresh);
          this.plotEl = fresh;
          pick.blur();
        });
        plotHead.append(" ", pick);
      }
      const plotPanel = el("div", { class: "panel" }, plotHead, this.plotEl);
      sec.append(el("div", { class: "lower" }, abPanel, plotPanel));
      sec.append(this.table());
      this.apply();
      return sec;
    }

    colorbar() {
      const [lo, hi] = this.s.map_range;
      const bar = el("div", { class: "bar" });
      bar.style.background = "linear-gradient(to right, " + DATA.colormap.join(", ") + ")";
      const wrap = el("div", { class: "bar-wrap" }, bar);
      for (let k = Math.ceil(lo); k <= Math.floor(hi); k++) {
        const tick = el("span", { class: "tick" }, "10", el("sup", { text: String(k).replace("-", "−") }));
        tick.style.left = (100 * (k - lo) / (hi - lo)) + "%";
        wrap.append(tick);
      }
      const p = DATA.map_percentiles;
      const caption = el("span", { class: "caption" },
        "per-pixel relMSE = mean over channels of (I−R)²/(R²+0.01), log scale from the " + ordinal(p[0]) + " to the " +
        ordinal(p[1]) + " percentile of all runs of this scene",
        this.s.nonfinite_pixels > 0 ? ["; ", el("span", { class: "swatch-nonfinite" }), this.s.nonfinite_pixels + " non-finite pixels"] : null);
      return el("div", { class: "colorbar" }, el("span", { class: "label", text: "relMSE map" }),
        el("span", { class: "end mono", text: sci(Math.pow(10, lo)) }), wrap,
        el("span", { class: "end mono", text: sci(Math.pow(10, hi)) }), caption);
    }

    /** The log-log convergence plot as inline SVG. */
    plot() {
      const W = 640, H = 374, L = 58, Rm = 138, T = 26, B = 58;
      const corr = this.plotKind === "corrected";
      const KEY = corr ? "relmse_corrected" : "relmse", TKEY = corr ? "relmse_trimmed_corrected" : "relmse_trimmed";
      const what = corr ? "noise-corrected relMSE" : "relMSE";
      const root = svg("svg", { class: "plot", viewBox: "0 0 " + W + " " + H, role: "img",
        "aria-label": what + " against time, log-log", "data-kind": this.plotKind });
      // Values ≤ 0 (below the reference's noise) have no place on a log scale: left out.
      const positive = (p, k) => finite(p[k]) && p[k] > 0;
      const series = this.s.runs
        .map((r) => ({ r, pts: r.convergence.filter((p) => p.seconds > 0 && (positive(p, KEY) || positive(p, TKEY))) }))
        .filter((x) => x.pts.length > 0);
      if (series.length === 0) {
        root.append(svg("text", { x: W / 2, y: H / 2, "text-anchor": "middle", text:
          this.s.reference_png ? "no convergence data" : "no reference: no convergence data" }));
        return root;
      }
      const xs = [], ys = [];
      for (const { pts } of series) for (const p of pts) {
        xs.push(p.seconds);
        if (positive(p, KEY)) ys.push(p[KEY]);
        if (positive(p, TKEY)) ys.push(p[TKEY]);
      }
      const range = (v) => {
        let a = Math.log10(Math.min(...v)), b = Math.log10(Math.max(...v));
        if (b - a < 0.3) { const c = (a + b) / 2; a = c - 0.15; b = c + 0.15; }
        const pad = (b - a) * 0.06;
        return [a - pad, b + pad];
      };
      const [x0, x1] = range(xs), [y0, y1] = range(ys);
      const X = (v) => L + (Math.log10(v) - x0) / (x1 - x0) * (W - L - Rm);
      const Y = (v) => T + (y1 - Math.log10(v)) / (y1 - y0) * (H - T - B);
      const g = svg("g", {});
      root.append(g);
      // Grid and ticks: decades labelled; 2× and 5× labelled too when under two decades show.
      const axisTicks = (a, b) => {
        const out = [];
        for (let k = Math.floor(a); k <= Math.ceil(b); k++) {
          for (let m = 1; m < 10; m++) {
            const v = m * Math.pow(10, k), l = Math.log10(v);
            if (l < a || l > b) continue;
            out.push({ v, k, m, major: m === 1 });
          }
        }
        const decades = out.filter((t) => t.major).length;
        for (const t of out) t.label = t.major || (decades < 2 && (t.m === 2 || t.m === 5));
        return out;
      };
      const num = (t) => {
        if (t.k >= -2 && t.k <= 3) return String(+(t.m * Math.pow(10, t.k)).toPrecision(2));
        return t.m + "e" + t.k;
      };
      for (const t of axisTicks(x0, x1)) {
        const x = X(t.v);
        g.append(svg("line", { class: t.major ? "grid-major" : "grid-minor", x1: x, x2: x, y1: T, y2: H - B }));
        g.append(svg("line", { class: "axis", x1: x, x2: x, y1: H - B, y2: H - B + (t.major ? 5 : 3) }));
        if (t.label) g.append(svg("text", { x, y: H - B + 17, "text-anchor": "middle", text: num(t) }));
      }
      for (const t of axisTicks(y0, y1)) {
        const y = Y(t.v);
        g.append(svg("line", { class: t.major ? "grid-major" : "grid-minor", x1: L, x2: W - Rm, y1: y, y2: y }));
        g.append(svg("line", { class: "axis", x1: L - (t.major ? 5 : 3), x2: L, y1: y, y2: y }));
        if (t.label) {
          const txt = svg("text", { x: L - 8, y: y + 4, "text-anchor": "end" });
          if (t.major) {
            txt.append(svg("tspan", { text: "10" }), svg("tspan", { dy: "-6", "font-size": "9", text: String(t.k).replace("-", "−") }));
          } else {
            txt.textContent = num(t);
          }
          g.append(txt);
        }
      }
      g.append(svg("line", { class: "axis", x1: L, x2: W - Rm, y1: H - B, y2: H - B }));
      g.append(svg("line", { class: "axis", x1: L, x2: L, y1: T, y2: H - B }));
      g.append(svg("text", { x: (L + W - Rm) / 2, y: H - B + 36, "text-anchor": "middle", text: "time (s, training included)" }));
      g.append(svg("text", { x: 14, y: (T + H - B) / 2, "text-anchor": "middle",
        transform: "rotate(-90 14 " + (T + H - B) / 2 + ")", text: what }));
      g.append(svg("text", { class: "title", x: L, y: 16, text: what + " against time, log-log" }));
      // Say so when values below the reference's noise (≤ 0) had to be left out.
      const dropped = this.s.runs.some((r) => r.convergence.some((p) => p.seconds > 0 && finite(p[KEY]) && p[KEY] <= 0 ||
        finite(p[TKEY]) && p[TKEY] <= 0));
      if (dropped) {
        g.append(svg("text", { class: "plot-note", x: L, y: H - 5, text: "values ≤ 0 (below the reference's own noise) are left out" }));
      }
      // Lines: solid relMSE, dashed trimmed.
      for (const { r, pts } of series) {
        const c = colourOf(r.integrator);
        const line = (key, dash) => {
          const ok = pts.filter((p) => p[key] > 0 && finite(p[key]));
          if (!ok.length) return;
          g.append(svg("polyline", { fill: "none", stroke: c, "stroke-width": dash ? 1.4 : 2, "stroke-dasharray": dash ? "5 4" : "none",
            "stroke-linejoin": "round", points: ok.map((p) => X(p.seconds).toFixed(1) + "," + Y(p[key]).toFixed(1)).join(" ") }));
          for (const p of ok) {
            const dot = svg("circle", { cx: X(p.seconds).toFixed(1), cy: Y(p[key]).toFixed(1), r: dash ? 1.8 : 2.6, fill: c });
            dot.append(svg("title", { text: r.integrator + ": " + p.seconds.toFixed(2) + " s, " + p.spp + " spp, " +
              (dash ? "trimmed " : "") + what + " " + sci(p[key]) }));
            g.append(dot);
          }
        };
        line(KEY, false);
        line(TKEY, true);
      }
      // Legend, top right.
      const rows = series.length + 2, lw = Rm - 14, lh = 16 * rows + 10;
      const lx = W - Rm + 10, ly = T;
      const leg = svg("g", {}, svg("rect", { class: "legend-box", x: lx, y: ly, width: lw, height: lh, rx: 4 }));
      series.forEach(({ r }, i) => {
        const y = ly + 14 + 16 * i;
        leg.append(svg("line", { x1: lx + 8, x2: lx + 30, y1: y - 4, y2: y - 4, stroke: colourOf(r.integrator), "stroke-width": 2.2 }));
        leg.append(svg("text", { class: "legend", x: lx + 36, y, text: r.integrator }));
      });
      const y2 = ly + 14 + 16 * series.length;
      leg.append(svg("line", { x1: lx + 8, x2: lx + 30, y1: y2 - 4, y2: y2 - 4, stroke: "#c8c8cc", "stroke-width": 2 }));
      leg.append(svg("text", { class: "legend", x: lx + 36, y: y2, text: corr ? "corrected" : "relMSE" }));
      leg.append(svg("line", { x1: lx + 8, x2: lx + 30, y1: y2 + 12, y2: y2 + 12, stroke: "#c8c8cc", "stroke-width": 1.4, "stroke-dasharray": "5 4" }));
      leg.append(svg("text", { class: "legend", x: lx + 36, y: y2 + 16, text: "trimmed" }));
      root.append(leg);
      return root;
    }

    /** The scene's tables: how each run spent its time, then its errors and speed-ups by relMSE
     * variant (headline first); best value per column (per variant block) highlighted. */
    table() {
      const runs = this.s.runs;
      // [the value as shown (ties and zeros as the reader sees them), which is best ("min"/"max"/
      // null), whether only values > 0 compete, text]
      const shown = (x, d) => (finite(x) ? Number(x.toFixed(d)) : null);
      const perSpp = (r) => (r.spp > 0 ? 1e3 * r.seconds_rendering / r.spp : null);
      const runCols = [
        [(r) => r.spp, "max", false, (r) => String(r.spp)],
        [(r) => shown(r.seconds_training, 2), "min", true, (r) => fixed(r.seconds_training, 2)],
        [(r) => shown(r.seconds_total, 2), "min", false, (r) => fixed(r.seconds_total, 2)],
        [(r) => shown(r.training_share, 3), "min", true, (r) => percent(r.training_share)],
        [(r) => shown(perSpp(r), 3), "min", false, (r) => fixed(perSpp(r), 3)],
        [(r) => shown(r.cost_ratio, 2), "min", false, (r) => speed(r.cost_ratio)],
        [(r) => shown(r.guiding_memory_bytes / 1e6, 3), "min", true, (r) => mb(r.guiding_memory_bytes)],
        [(r) => r.cache_records, null, false, (r) => String(r.cache_records)],
        [(r) => r.nonfinite_samples, null, false, (r) => String(r.nonfinite_samples), "warn"],
      ];
      const bestOf = (cols, rows) => cols.map(([get, dir, positive]) => {
        if (!dir) return null;
        const v = rows.map(get).filter((x) => finite(x) && (!positive || x > 0));
        // Nothing to single out with fewer than two values or when all are equal.
        if (v.length < 2 || Math.min(...v) === Math.max(...v)) return null;
        return dir === "min" ? Math.min(...v) : Math.max(...v);
      });
      // Roulette and splitting by the cache (rrs=adrrs|ears): what a camera sample became.
      const splitting = (r) => (finite(r.paths_per_sample) && finite(r.rays_per_sample)
        ? el("span", { class: "opts", text: fixed(r.paths_per_sample, 2) + " paths, " + fixed(r.rays_per_sample, 1) + " rays per sample"
            + (finite(r.rrs_learnt_share) && r.rrs_learnt_share < 1 ? ", learnt in " + fixed(100 * r.rrs_learnt_share, 0) + " % of samples" : "")
            + (finite(r.rrs_memory_bytes) ? ", roulette cache " + fixed(r.rrs_memory_bytes / 1e6, 3) + " MB" : "") })
        : null);
      const nameCell = (r) => el("td", {}, el("span", { class: "dot", style: "background:" + colourOf(r.integrator) }), r.integrator,
        r.opts.length ? el("span", { class: "opts", text: r.opts.join(" ") }) : null, splitting(r));
      const cellsOf = (cols, best, r) => cols.map(([get, , , text, warn], i) => {
        const v = get(r);
        const cls = best[i] !== null && v === best[i] ? "best" : warn && v > 0 ? "warn" : null;
        return el("td", { class: cls, text: text(r) });
      });

      const runBest = bestOf(runCols, runs);
      const runBody = el("tbody", {});
      for (const r of runs) runBody.append(el("tr", {}, nameCell(r), cellsOf(runCols, runBest, r)));
      const runTable = el("table", { class: "results runs" },
        el("thead", {}, el("tr", {}, DATA.run_columns.map((c) => el("th", { text: c })))), runBody);

      const parts = [runTable];
      if (this.s.reference_png && runs.length) {
        const errBody = el("tbody", {});
        for (const v of this.s.variants) {
          const rel = (r) => r["relmse" + v.suffix];
          const errCols = [
            // A corrected value ≤ 0 (below the reference's noise) is the lowest error: it competes.
            [(r) => (finite(rel(r)) ? Number(rel(r).toPrecision(4)) : null), "min", false, (r) => relText(rel(r))],
            [(r) => shown(r["speedup" + v.suffix], 2), "max", false, (r) => speed(r["speedup" + v.suffix])],
            [(r) => shown(r["per_sample_gain" + v.suffix], 2), "max", false, (r) => speed(r["per_sample_gain" + v.suffix])],
            [(r) => shown(r["equal_time_speedup" + v.suffix], 2), "max", false, (r) => speed(r["equal_time_speedup" + v.suffix])],
          ];
          const best = bestOf(errCols, runs);
          runs.forEach((r, i) => {
            const tr = el("tr", { class: i === 0 ? "block-start" : null, "data-variant": v.suffix || "plain" },
              el("td", { class: "metric", text: i === 0 ? v.label : "" }), nameCell(r), cellsOf(errCols, best, r));
            errBody.append(tr);
          });
        }
        parts.push(el("table", { class: "results errors" },
          el("thead", {}, el("tr", {}, DATA.error_columns.map((c) => el("th", { text: c })))), errBody));
        if (belowNoise(this.s)) parts.push(el("p", { class: "note below-noise" }, emphasis(DATA.below_noise_note.replace(/\*/g, "**"))));
      }
      return el("div", { class: "table-wrap" }, parts,
        el("p", { class: "definition" }, emphasis(DATA.metric),
          " Highlighted: the best value of each column (lowest error, time, cost and memory — training time, share and memory among the runs that have them — highest spp, speed-up and gain). Memory in MB = 10⁶ bytes. Recorded definition: " +
          DATA.meta.relmse_definition));
    }
  }

  /** The budget's decomposition table: per scene and method, the measured speed-up on the
   * headline metric in its three factors. */
  function buildSummary() {
    const rows = [];
    let below = false;
    DATA.scenes.forEach((s, i) => {
      const h = headlineOf(s);
      if (!s.reference_png || !h) return;
      below = below || belowNoise(s);
      const mixed = DATA.scenes.some((o) => o.reference_png && headlineOf(o) && headlineOf(o).corrected) &&
        DATA.scenes.some((o) => o.reference_png && headlineOf(o) && !headlineOf(o).corrected);
      for (const r of s.runs) {
        if (r.integrator === "path") continue;
        rows.push(el("tr", {},
          el("td", {}, el("a", { href: "#" + idOf(s.name, i), text: s.name + (mixed && !h.corrected ? " *" : "") })),
          el("td", {}, el("span", { class: "dot", style: "background:" + colourOf(r.integrator) }), r.integrator,
            r.opts.length ? el("span", { class: "opts", text: r.opts.join(" ") }) : null),
          el("td", { text: speed(r["per_sample_gain" + h.suffix]) }),
          el("td", { text: speed(r.cost_ratio) }),
          el("td", { text: percent(r.training_share) }),
          el("td", { class: "strong", text: speed(r["equal_time_speedup" + h.suffix]) }),
          el("td", { text: speed(r["speedup" + h.suffix]) })));
      }
    });
    if (!rows.length) return null;
    const notes = [el("p", { class: "note" }, DATA.equal_time_note)];
    if (below) notes.push(el("p", { class: "note below-noise" }, emphasis(DATA.below_noise_note.replace(/\*/g, "**"))));
    return el("section", { class: "summary", id: "decomposition" },
      el("h2", { text: "Where the time goes" }),
      el("p", { class: "caption" }, DATA.decomposition_caption),
      el("div", { class: "table-wrap" },
        el("table", { class: "results decomposition" },
          el("thead", {}, el("tr", {}, DATA.decomposition_columns.map((c) => el("th", { text: c })))),
          el("tbody", {}, rows))),
      notes);
  }

  function setActive(view) {
    if (activeScene === view) return;
    if (activeScene) activeScene.section.classList.remove("active");
    activeScene = view;
    view.section.classList.add("active");
  }

  document.addEventListener("keydown", (e) => {
    const t = e.target;
    if (!activeScene || e.ctrlKey || e.metaKey || e.altKey) return;
    if (t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA" || t.tagName === "BUTTON")) return;
    if (e.key === " ") {
      e.preventDefault();
      activeScene.flip();
    } else if (e.key === "m") {
      activeScene.setMode(activeScene.mode === "map" ? "image" : "map");
    } else if (e.key === "f") {
      activeScene.fit();
    }
  });
  window.addEventListener("resize", () => scenes.forEach((v) => v.apply()));

  // ---- self-check ------------------------------------------------------------------------

  function watchImages() {
    const imgs = Array.from(document.images);
    let pending = imgs.length;
    const settle = (img, ok) => {
      if (!ok) R.fail("image did not load: " + img.getAttribute("src"));
      pending -= 1;
      if (pending === 0) {
        R.imagesDone = true;
        R.update();
      }
    };
    for (const img of imgs) {
      if (img.complete) settle(img, img.naturalWidth > 0);
      else {
        img.addEventListener("load", () => settle(img, img.naturalWidth > 0), { once: true });
        img.addEventListener("error", () => settle(img, false), { once: true });
      }
    }
    if (imgs.length === 0) {
      R.imagesDone = true;
      R.update();
    }
  }

  buildHeader();
  const main = document.getElementById("scenes");
  const summary = buildSummary();
  if (summary) main.append(summary);
  DATA.scenes.forEach((s, i) => {
    const v = new SceneView(s, i);
    scenes.push(v);
    main.append(v.section);
  });
  if (scenes.length) setActive(scenes[0]);
  // Lay out again now that the sections are in the document and have sizes.
  scenes.forEach((v) => v.apply());
  R.plotsDrawn = scenes.every((v) => v.section.querySelector("svg.plot") !== null);
  if (!R.plotsDrawn) R.fail("a convergence plot is missing");
  watchImages();
  R.update();
})();
