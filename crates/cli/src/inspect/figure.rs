//! The inspector's pictures: false-colour maps of directional distributions (an equal-area disk
//! of the hemisphere, a latitude-longitude map of the sphere), laid out side by side with titles,
//! a caption and one shared colour bar; and a small RGB8 canvas with the drawing the spatial-cache
//! picture needs (text, circles, markers, blits), written as PNG.
//!
//! Conventions: pixel `(x, y)` is column `x`, row `y`, row 0 at the top; continuous coordinates
//! put the centre of pixel `(x, y)` at `(x + 0.5, y + 0.5)`. Text is the public-domain 8×8
//! bitmap font of `font8x8`, scaled by an integer factor. Colours are viridis
//! ([`crate::report::colormap::viridis`]); pixels outside a map's domain (NaN) get the figure
//! background [`BACKGROUND`], which is not a viridis colour.

use std::path::Path;

use render::spectrum::linear_to_srgb;

use crate::report::colormap::viridis;

/// The background of figures and of NaN pixels (outside a map's domain): white.
pub const BACKGROUND: [u8; 3] = [255, 255, 255];
/// The colour of text, tick marks and the colour bar's frame: near black.
pub const INK: [u8; 3] = [25, 25, 25];
/// Height in pixels of a line of text at text scale 1 (glyphs are at most as wide).
pub const GLYPH: u32 = 8;

/// Space around a figure's content, and between its panels, in pixels.
const MARGIN: u32 = 16;
/// Height of the colour bar in pixels.
const BAR_HEIGHT: u32 = 14;
/// How far the colour bar is inset from the content's sides (at least).
const BAR_INSET: u32 = 24;
/// Length of a tick mark below the colour bar.
const TICK_LEN: u32 = 5;
/// The largest text scale used in figures (16-pixel lines).
const TEXT_SCALE: u32 = 2;
/// Smallest horizontal gap between two tick labels.
const LABEL_GAP: u32 = 12;

/// A picture of values on a regular grid, row-major, row 0 at the top. NaN marks pixels outside
/// the domain (drawn in the background colour, e.g. the corners around a disk).
#[derive(Clone, Copy, Debug)]
pub struct Map<'a> {
    /// The panel's title, drawn above it (ASCII).
    pub title: &'a str,
    /// Columns of the grid.
    pub width: u32,
    /// Rows of the grid.
    pub height: u32,
    /// `width * height` values, row-major, row 0 at the top.
    pub values: &'a [f32],
}

impl Map<'_> {
    /// The map in false colour under `scale`, each value a `zoom`×`zoom` block (zoom 0 counts as
    /// 1); NaN pixels get [`BACKGROUND`].
    ///
    /// # Panics
    /// If `values` does not hold `width * height` values (a bug in the caller).
    pub fn render(&self, scale: &Scale, zoom: u32) -> Canvas {
        let n = self.width as usize * self.height as usize;
        assert_eq!(
            self.values.len(),
            n,
            "map '{}': {} values for {}x{}",
            self.title,
            self.values.len(),
            self.width,
            self.height
        );
        let zoom = zoom.max(1);
        let mut c = Canvas::new(self.width * zoom, self.height * zoom, BACKGROUND);
        for y in 0..self.height {
            for x in 0..self.width {
                let v = self.values[(y * self.width + x) as usize];
                if let Some(col) = scale.colour(v) {
                    c.fill_rect(x * zoom, y * zoom, zoom, zoom, col);
                }
            }
        }
        c
    }
}

/// Colour scale: logarithmic between min and max (values <= min get the lowest colour, 0 too),
/// or linear.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scale {
    /// `t = (ln v − ln min) / (ln max − ln min)` clamped to [0, 1]; `v <= 0` gives 0.
    Log {
        /// The value at the lowest colour (> 0).
        min: f32,
        /// The value at the highest colour.
        max: f32,
    },
    /// `t = (v − min) / (max − min)` clamped to [0, 1].
    Linear {
        /// The value at the lowest colour.
        min: f32,
        /// The value at the highest colour.
        max: f32,
    },
}

/// The `q`-quantile (q in [0, 1]) of sorted values by the nearest-rank rule: the smallest value
/// with at least a fraction `q` of the values at or below it.
fn quantile(sorted: &[f32], q: f64) -> f32 {
    let n = sorted.len();
    let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
    sorted[rank - 1]
}

impl Scale {
    /// A log scale for the finite positive values of all `maps` together (so that maps that
    /// share it are comparable): `max` is their 99.9th percentile (nearest rank), so at most
    /// 0.1 % of the pixels (a few fireflies or a sharp peak) saturate at the top colour and do
    /// not squash the rest; `min` is `max / 1e4` (four decades), or the 1st percentile of the
    /// positive values if that is larger (a map with little dynamic range then spans the whole
    /// colour map). If that leaves `min >= max` (all values nearly equal), `min = max / 10`.
    /// `Linear { min: 0, max: 1 }` when there is no finite positive value. Zeros and negative
    /// values do not count (they get the lowest colour); NaN and infinities do not count.
    pub fn auto(maps: &[&[f32]]) -> Scale {
        let mut pos: Vec<f32> =
            maps.iter().flat_map(|m| m.iter().copied()).filter(|v| v.is_finite() && *v > 0.0).collect();
        if pos.is_empty() {
            return Scale::Linear { min: 0.0, max: 1.0 };
        }
        pos.sort_by(f32::total_cmp);
        let max = quantile(&pos, 0.999);
        let mut min = (max * 1e-4).max(quantile(&pos, 0.01));
        if !(min < max) || !(min > 0.0) {
            min = max / 10.0;
        }
        Scale::Log { min, max }
    }

    /// The position of `v` on the colour map, in [0, 1]; NaN for NaN (outside the domain).
    /// A degenerate scale (`max <= min`) gives 1 above `min` and 0 otherwise.
    pub fn t(&self, v: f32) -> f64 {
        if v.is_nan() {
            return f64::NAN;
        }
        let v = v as f64;
        let (lo, hi, x) = match *self {
            Scale::Log { min, max } => {
                if !(v > 0.0) {
                    return 0.0;
                }
                ((min as f64).ln(), (max as f64).ln(), v.ln())
            }
            Scale::Linear { min, max } => (min as f64, max as f64, v),
        };
        if !(hi > lo) {
            return if x > lo { 1.0 } else { 0.0 };
        }
        ((x - lo) / (hi - lo)).clamp(0.0, 1.0)
    }

    /// The colour of `v`: viridis at [`Scale::t`], or `None` for NaN (draw the background).
    pub fn colour(&self, v: f32) -> Option<[u8; 3]> {
        let t = self.t(v);
        (!t.is_nan()).then(|| viridis(t))
    }

    /// The colour bar's ticks as (value, label), in increasing order: for Log the powers of ten
    /// within [min, max] labelled "1e-2", "1e0", … (if fewer than 3, then min, geometric mean
    /// and max labelled with two significant digits, "3.2e-2"); for Linear multiples of a round
    /// step (1, 2 or 5 times a power of ten) with at least 3 within [min, max].
    pub fn ticks(&self) -> Vec<(f32, String)> {
        match *self {
            Scale::Log { min, max } => {
                let (lmin, lmax) = ((min as f64).log10(), (max as f64).log10());
                if !(lmax > lmin) || !lmin.is_finite() || !lmax.is_finite() {
                    return vec![(max, format!("{max:.1e}"))];
                }
                let (k0, k1) = ((lmin - 1e-6).ceil() as i32, (lmax + 1e-6).floor() as i32);
                if k1 - k0 + 1 >= 3 {
                    (k0..=k1).map(|k| (10f32.powi(k), format!("1e{k}"))).collect()
                } else {
                    let mid = ((min as f64) * (max as f64)).sqrt() as f32;
                    [min, mid, max].into_iter().map(|v| (v, format!("{v:.1e}"))).collect()
                }
            }
            Scale::Linear { min, max } => {
                let range = max as f64 - min as f64;
                if !(range > 0.0) || !range.is_finite() {
                    return vec![(min, format!("{min}"))];
                }
                // Steps are at most 2.5x the raw step, so at least 3 multiples fit.
                let raw = range / 7.5;
                let mag = 10f64.powf(raw.log10().floor());
                let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
                let decimals = (-(step.log10().floor())).max(0.0) as usize;
                let exp = !(1e-3..1e5).contains(&step);
                let first = (min as f64 / step - 1e-9).ceil() as i64;
                let last = (max as f64 / step + 1e-9).floor() as i64;
                (first..=last)
                    .map(|i| {
                        let v = i as f64 * step;
                        let label = if exp { format!("{v:e}") } else { format!("{v:.decimals$}") };
                        (v as f32, label)
                    })
                    .collect()
            }
        }
    }
}

/// An RGB8 canvas.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Canvas {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `3 * width * height` bytes, sRGB, row-major, row 0 at the top.
    pub rgb: Vec<u8>,
}

impl Canvas {
    /// A canvas filled with `background`.
    pub fn new(width: u32, height: u32, background: [u8; 3]) -> Canvas {
        let n = width as usize * height as usize;
        Canvas { width, height, rgb: background.repeat(n) }
    }

    /// A linear-RGB image (row-major, row 0 at the top) tone-mapped like the renderer's PNG:
    /// multiplied by `2^exposure_ev`, clamped to [0, 1] (non-finite values to 0) and sRGB
    /// encoded.
    ///
    /// # Panics
    /// If `rgb` does not hold `width * height` pixels (a bug in the caller).
    pub fn from_linear_rgb(width: u32, height: u32, rgb: &[[f32; 3]], exposure_ev: f32) -> Canvas {
        assert_eq!(rgb.len(), width as usize * height as usize, "{} pixels for {width}x{height}", rgb.len());
        let k = exposure_ev.exp2();
        let bytes = rgb
            .iter()
            .flat_map(|p| {
                p.map(|v| {
                    let v = v * k;
                    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
                    (linear_to_srgb(v) * 255.0 + 0.5) as u8
                })
            })
            .collect();
        Canvas { width, height, rgb: bytes }
    }

    /// The colour of pixel `(x, y)`, or `None` outside the canvas.
    // Offered to the inspector's pictures, which may not use it: not a dead-code warning.
    #[allow(dead_code)]
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// Set pixel `(x, y)` (signed, so callers can draw past the edges); outside is ignored.
    pub fn set(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        self.blend(x, y, colour, 1.0);
    }

    /// Blend `colour` over pixel `(x, y)` with opacity `alpha` in [0, 1]; outside is ignored.
    pub fn blend(&mut self, x: i64, y: i64, colour: [u8; 3], alpha: f32) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 || !(alpha > 0.0) {
            return;
        }
        let a = alpha.min(1.0);
        let i = 3 * (y as usize * self.width as usize + x as usize);
        for (c, dst) in self.rgb[i..i + 3].iter_mut().enumerate() {
            *dst = if a >= 1.0 { colour[c] } else { (*dst as f32 * (1.0 - a) + colour[c] as f32 * a + 0.5) as u8 };
        }
    }

    /// Fill the rectangle of `w`×`h` pixels at `(x, y)` (clipped).
    pub fn fill_rect(&mut self, x: u32, y: u32, w: u32, h: u32, colour: [u8; 3]) {
        let (x1, y1) = (x.saturating_add(w).min(self.width), y.saturating_add(h).min(self.height));
        for yy in y.min(y1)..y1 {
            let row = 3 * yy as usize * self.width as usize;
            for xx in x.min(x1)..x1 {
                let i = row + 3 * xx as usize;
                self.rgb[i..i + 3].copy_from_slice(&colour);
            }
        }
    }

    /// Draw the one-pixel outline of the `w`×`h` rectangle at `(x, y)` (clipped).
    pub fn rect_outline(&mut self, x: i64, y: i64, w: i64, h: i64, colour: [u8; 3]) {
        if w <= 0 || h <= 0 {
            return;
        }
        for i in 0..w {
            self.set(x + i, y, colour);
            self.set(x + i, y + h - 1, colour);
        }
        for j in 0..h {
            self.set(x, y + j, colour);
            self.set(x + w - 1, y + j, colour);
        }
    }

    /// Draw `s` with its top-left corner at `(x, y)` in the 8×8 bitmap font, spaced
    /// proportionally (each glyph as wide as its ink, then one blank column; a space is 3
    /// columns wide), each font pixel a `scale`×`scale` block (0 counts as 1), on one line.
    /// Characters outside printable ASCII (including newlines) are drawn as '?'. Clipped; only
    /// pixels inside the box `text_width(s, scale)` × `8 * scale` at `(x, y)` change.
    pub fn text(&mut self, x: i32, y: i32, s: &str, colour: [u8; 3], scale: u32) {
        let scale = scale.max(1) as i64;
        let mut pen = x as i64;
        for ch in s.chars() {
            let (glyph, left, width) = glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..width as i64 {
                    if bits & (1 << (col + left as i64)) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                self.set(pen + col * scale + dx, y as i64 + row as i64 * scale + dy, colour);
                            }
                        }
                    }
                }
            }
            pen += (width + 1) as i64 * scale;
        }
    }

    /// The outline of the circle of radius `r` about `(cx, cy)` (continuous coordinates: pixel
    /// `(x, y)` has its centre at `(x + 0.5, y + 0.5)`), a one-pixel anti-aliased line: a pixel
    /// whose centre is at distance `d` gets `colour` with opacity `alpha * (1 − |d − r|)`, so
    /// only pixels within `r ± 1` change. Clipped.
    pub fn circle(&mut self, cx: f32, cy: f32, r: f32, colour: [u8; 3], alpha: f32) {
        if !(r >= 0.0) || !cx.is_finite() || !cy.is_finite() || !r.is_finite() {
            return;
        }
        let (x0, x1) =
            (((cx - r - 1.0).floor() as i64).max(0), ((cx + r + 1.0).ceil() as i64).min(self.width as i64 - 1));
        let (y0, y1) =
            (((cy - r - 1.0).floor() as i64).max(0), ((cy + r + 1.0).ceil() as i64).min(self.height as i64 - 1));
        for y in y0..=y1 {
            let dy = y as f32 + 0.5 - cy;
            for x in x0..=x1 {
                let dx = x as f32 + 0.5 - cx;
                let cover = 1.0 - ((dx * dx + dy * dy).sqrt() - r).abs();
                if cover > 0.0 {
                    self.blend(x, y, colour, alpha * cover);
                }
            }
        }
    }

    /// A filled disc of radius `r` about `(cx, cy)` (continuous coordinates), its edge
    /// anti-aliased over one pixel, with opacity `alpha`. Clipped.
    // Offered to the inspector's pictures, which may not use it: not a dead-code warning.
    pub fn disc(&mut self, cx: f32, cy: f32, r: f32, colour: [u8; 3], alpha: f32) {
        if !(r > 0.0) || !cx.is_finite() || !cy.is_finite() || !r.is_finite() {
            return;
        }
        let (x0, x1) =
            (((cx - r - 1.0).floor() as i64).max(0), ((cx + r + 1.0).ceil() as i64).min(self.width as i64 - 1));
        let (y0, y1) =
            (((cy - r - 1.0).floor() as i64).max(0), ((cy + r + 1.0).ceil() as i64).min(self.height as i64 - 1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                let cover = (r + 0.5 - (dx * dx + dy * dy).sqrt()).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend(x, y, colour, alpha * cover);
                }
            }
        }
    }

    /// A crosshair at `(x, y)` (continuous coordinates), visible on any background: four arms
    /// from 4 to 12 pixels off the centre, each a one-pixel line in `colour` inside a white
    /// band 3 pixels wide inside a black band 5 pixels wide (so one of the two always
    /// contrasts), with the centre left free so the marked pixel stays visible.
    pub fn marker(&mut self, x: f32, y: f32, colour: [u8; 3]) {
        if !x.is_finite() || !y.is_finite() {
            return;
        }
        let (px, py) = (x.floor() as i64, y.floor() as i64);
        let (inner, outer) = (4i64, 12i64);
        for (half, c) in [(2i64, [0, 0, 0]), (1, [255, 255, 255]), (0, colour)] {
            // Each layer runs `half` pixels past the arm's ends, as wide across it.
            for d in inner - half..=outer + half {
                for o in -half..=half {
                    for (sx, sy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                        self.set(px + sx * d + sy * o, py + sy * d + sx * o, c);
                    }
                }
            }
        }
    }

    /// This canvas enlarged `zoom` times (0 counts as 1), each pixel a `zoom`×`zoom` block
    /// (nearest neighbour), e.g. to draw a small render before circles go on it.
    // Offered to the inspector's pictures, which may not use it: not a dead-code warning.
    pub fn upscale(&self, zoom: u32) -> Canvas {
        let z = zoom.max(1);
        let mut c = Canvas::new(self.width * z, self.height * z, BACKGROUND);
        for y in 0..self.height {
            for x in 0..self.width {
                if let Some(p) = self.pixel(x, y) {
                    c.fill_rect(x * z, y * z, z, z, p);
                }
            }
        }
        c
    }

    /// Copy `other` onto this canvas with its top-left corner at `(x, y)` (clipped).
    pub fn blit(&mut self, other: &Canvas, x: i32, y: i32) {
        for oy in 0..other.height {
            let ty = y as i64 + oy as i64;
            if ty < 0 || ty >= self.height as i64 {
                continue;
            }
            let ox0 = (-(x as i64)).max(0) as u32;
            let ox1 = (self.width as i64 - x as i64).clamp(0, other.width as i64) as u32;
            if ox0 >= ox1 {
                return;
            }
            let src = 3 * (oy as usize * other.width as usize);
            let dst = 3 * (ty as usize * self.width as usize + (x as i64 + ox0 as i64) as usize);
            let n = 3 * (ox1 - ox0) as usize;
            self.rgb[dst..dst + n].copy_from_slice(&other.rgb[src + 3 * ox0 as usize..src + 3 * ox0 as usize + n]);
        }
    }

    /// Write the canvas as an 8-bit RGB PNG, atomically (a temporary file beside `path`, then
    /// a rename). Errors name `path`.
    pub fn write_png(&self, path: &Path) -> Result<(), String> {
        let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let tmp = path.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        image::save_buffer_with_format(
            &tmp,
            &self.rgb,
            self.width,
            self.height,
            image::ColorType::Rgb8,
            image::ImageFormat::Png,
        )
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            format!("{}: cannot write PNG: {e}", path.display())
        })?;
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            format!("{}: cannot write: {e}", path.display())
        })
    }
}

/// The font's glyph for `ch` ('?' for anything but printable ASCII), with the first column
/// and the number of columns its ink spans (3 blank columns for a space).
fn glyph(ch: char) -> ([u8; 8], u32, u32) {
    let code = if (' '..='~').contains(&ch) { ch as usize } else { '?' as usize };
    let g = font8x8::legacy::BASIC_LEGACY[code];
    let ink = g.iter().fold(0u8, |a, b| a | b);
    if ink == 0 {
        return (g, 0, 3);
    }
    let left = ink.trailing_zeros();
    (g, left, 8 - ink.leading_zeros() - left)
}

/// The width in pixels of `s` drawn by [`Canvas::text`] at `scale` (from the first glyph's
/// first column to the last glyph's last column).
pub fn text_width(s: &str, scale: u32) -> u32 {
    let cols: u32 = s.chars().map(|c| glyph(c).2 + 1).sum();
    cols.saturating_sub(1) * scale.max(1)
}

/// Where [`figure`] puts things (pixels in the figure).
#[derive(Clone, Debug, PartialEq)]
struct Layout {
    width: u32,
    height: u32,
    zoom: Vec<u32>,
    caption: (u32, u32, u32),
    /// Per map: (x, y) of the title, and of the panel.
    titles: Vec<(u32, u32)>,
    title_scale: u32,
    panels: Vec<(u32, u32)>,
    /// The colour bar's rectangle (x, y, w, h), frame outside it.
    bar: (u32, u32, u32, u32),
    /// Kept ticks as (x column, label).
    ticks: Vec<(u32, String)>,
    tick_scale: u32,
    labels_y: u32,
    scale_label: (u32, u32, u32),
}

/// The integer zoom that makes the longer side of a `w`×`h` map about `panel_px` (at least 1).
fn zoom_for(w: u32, h: u32, panel_px: u32) -> u32 {
    let long = w.max(h).max(1);
    ((panel_px as f64 / long as f64).round() as u32).max(1)
}

/// Where everything of [`figure`] goes; the tests read it to find panels and the bar.
fn layout(maps: &[Map], scale: &Scale, caption: &str, scale_label: &str, panel_px: u32) -> Layout {
    let zoom: Vec<u32> = maps.iter().map(|m| zoom_for(m.width, m.height, panel_px)).collect();
    let sizes: Vec<(u32, u32)> = maps.iter().zip(&zoom).map(|(m, z)| (m.width * z, m.height * z)).collect();
    // One text size throughout; a title wider than its panel widens the panel's slot.
    let title_scale = TEXT_SCALE;
    let slots: Vec<u32> = maps.iter().zip(&sizes).map(|(m, s)| s.0.max(text_width(m.title, title_scale))).collect();
    let panels_w = slots.iter().sum::<u32>() + MARGIN * (slots.len().saturating_sub(1) as u32);
    let panels_h = sizes.iter().map(|s| s.1).max().unwrap_or(0);

    // Ticks and their labels decide the bar's smallest width.
    let raw_ticks = scale.ticks();
    let tick_scale = TEXT_SCALE;
    let label_w = raw_ticks.iter().map(|(_, l)| text_width(l, tick_scale)).max().unwrap_or(0);
    // The bar is inset by BAR_INSET on each side (the same in figures that get stacked),
    // more if the end labels, centred on the ends, would not fit in the margin.
    let pad = BAR_INSET.max((label_w / 2 + 4).saturating_sub(MARGIN));
    let min_bar = 4 * (label_w + LABEL_GAP);
    let mut content_w =
        panels_w.max(min_bar + 2 * pad).max(text_width(caption, TEXT_SCALE)).max(text_width(scale_label, TEXT_SCALE));
    content_w = content_w.max(1);
    let width = content_w + 2 * MARGIN;

    let caption_scale = TEXT_SCALE;
    let caption_pos = (MARGIN, MARGIN, caption_scale);
    let mut y = MARGIN + if caption.is_empty() { 0 } else { GLYPH * caption_scale + 12 };
    let title_y = y;
    let has_titles = maps.iter().any(|m| !m.title.is_empty());
    if has_titles {
        y += GLYPH * title_scale + 6;
    }
    let panel_y = y;
    let x0 = MARGIN + (content_w - panels_w) / 2;
    let mut x = x0;
    let mut titles = Vec::new();
    let mut panels = Vec::new();
    for ((m, s), slot) in maps.iter().zip(&sizes).zip(&slots) {
        titles.push((x + (slot - text_width(m.title, title_scale)) / 2, title_y));
        panels.push((x + (slot - s.0) / 2, panel_y));
        x += slot + MARGIN;
    }
    y += panels_h + if maps.is_empty() { 0 } else { MARGIN + 4 };

    let bar_x = MARGIN + pad;
    let bar_w = content_w - 2 * pad;
    let bar = (bar_x, y, bar_w, BAR_HEIGHT);
    y += BAR_HEIGHT + TICK_LEN + 4;
    let labels_y = y;
    // Tick columns, then thin them to every k-th so that labels do not overlap.
    let cols: Vec<(u32, String)> = raw_ticks
        .into_iter()
        .filter_map(|(v, l)| {
            let t = scale.t(v);
            (t.is_finite()).then(|| (bar_x + (t * (bar_w.max(1) - 1) as f64).round() as u32, l))
        })
        .collect();
    let mut k = 1;
    let ticks = loop {
        let kept: Vec<(u32, String)> = cols.iter().step_by(k).cloned().collect();
        let ok = kept.windows(2).all(|w| {
            let need = (text_width(&w[0].1, tick_scale) + text_width(&w[1].1, tick_scale)) / 2 + LABEL_GAP;
            w[1].0 - w[0].0 >= need
        });
        if ok || kept.len() <= 2 {
            break kept;
        }
        k += 1;
    };
    y += GLYPH * tick_scale + 8;
    let sl_scale = TEXT_SCALE;
    let scale_label_pos = (MARGIN + (content_w - text_width(scale_label, sl_scale)) / 2, y, sl_scale);
    if !scale_label.is_empty() {
        y += GLYPH * sl_scale;
    }
    let height = y + MARGIN;
    Layout {
        width,
        height,
        zoom,
        caption: caption_pos,
        titles,
        title_scale,
        panels,
        bar,
        ticks,
        tick_scale,
        labels_y,
        scale_label: scale_label_pos,
    }
}

/// One figure: the maps side by side (each scaled up by an integer zoom so that its longer side
/// is about `panel_px`), a title above each, a caption line at the top, and one horizontal colour
/// bar for the shared scale at the bottom, with at least 3 tick labels (powers of ten for Log,
/// e.g. "1e-2") and `scale_label` (e.g. "density per sr") centred below it. White background,
/// 16-pixel margins; all text at scale 2 (16-pixel lines). The figure (or a panel's slot) is
/// widened, not the text cut or shrunk, when a caption, title or label is longer.
///
/// # Panics
/// If a map's `values` does not hold `width * height` values (a bug in the caller).
pub fn figure(maps: &[Map], scale: &Scale, caption: &str, scale_label: &str, panel_px: u32) -> Canvas {
    let l = layout(maps, scale, caption, scale_label, panel_px);
    let mut c = Canvas::new(l.width, l.height, BACKGROUND);
    c.text(l.caption.0 as i32, l.caption.1 as i32, caption, INK, l.caption.2);
    for (i, m) in maps.iter().enumerate() {
        let (tx, ty) = l.titles[i];
        c.text(tx as i32, ty as i32, m.title, INK, l.title_scale);
        let (px, py) = l.panels[i];
        c.blit(&m.render(scale, l.zoom[i]), px as i32, py as i32);
    }
    let (bx, by, bw, bh) = l.bar;
    for i in 0..bw {
        let t = if bw > 1 { i as f64 / (bw - 1) as f64 } else { 0.0 };
        c.fill_rect(bx + i, by, 1, bh, viridis(t));
    }
    c.rect_outline(bx as i64 - 1, by as i64 - 1, bw as i64 + 2, bh as i64 + 2, INK);
    for (x, label) in &l.ticks {
        c.fill_rect(*x, by + bh + 1, 1, TICK_LEN, INK);
        let w = text_width(label, l.tick_scale) as i32;
        c.text(*x as i32 - w / 2, l.labels_y as i32, label, INK, l.tick_scale);
    }
    c.text(l.scale_label.0 as i32, l.scale_label.1 as i32, scale_label, INK, l.scale_label.2);
    c
}

/// Several figures stacked vertically (e.g. the disk row above the lat-long row), each centred
/// horizontally, `gap` pixels apart, on [`BACKGROUND`].
pub fn stack(figures: &[Canvas], gap: u32) -> Canvas {
    let width = figures.iter().map(|f| f.width).max().unwrap_or(0);
    let height = figures.iter().map(|f| f.height).sum::<u32>() + gap * figures.len().saturating_sub(1) as u32;
    let mut c = Canvas::new(width, height, BACKGROUND);
    let mut y = 0;
    for f in figures {
        c.blit(f, ((width - f.width) / 2) as i32, y as i32);
        y += f.height + gap;
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant(v: f32, w: u32, h: u32) -> Vec<f32> {
        vec![v; (w * h) as usize]
    }

    /// The colour at the centre of panel `i` of a figure.
    fn panel_centre(fig: &Canvas, l: &Layout, maps: &[Map], i: usize) -> [u8; 3] {
        let (px, py) = l.panels[i];
        let (w, h) = (maps[i].width * l.zoom[i], maps[i].height * l.zoom[i]);
        fig.pixel(px + w / 2, py + h / 2).expect("inside")
    }

    #[test]
    fn log_scale_maps_min_max_and_geometric_mean() {
        let (min, max) = (1e-3f32, 10.0f32);
        let scale = Scale::Log { min, max };
        let gm = ((min as f64) * (max as f64)).sqrt() as f32;
        let cases = [(min, 0.0), (max, 1.0), (gm, 0.5), (min / 10.0, 0.0), (0.0, 0.0), (-1.0, 0.0), (1e6, 1.0)];
        for (v, t) in cases {
            let vals = constant(v, 8, 8);
            let maps = [Map { title: "m", width: 8, height: 8, values: &vals }];
            let fig = figure(&maps, &scale, "c", "s", 64);
            let l = layout(&maps, &scale, "c", "s", 64);
            assert_eq!(panel_centre(&fig, &l, &maps, 0), viridis(t), "value {v}");
        }
        // A linear scale's midpoint is the arithmetic mean.
        assert_eq!(Scale::Linear { min: 2.0, max: 4.0 }.colour(3.0), Some(viridis(0.5)));
        assert_eq!(Scale::Linear { min: 2.0, max: 4.0 }.colour(f32::NAN), None);
    }

    #[test]
    fn nan_pixels_get_the_background() {
        let mut vals = constant(1.0, 4, 4);
        vals[5] = f32::NAN; // (x 1, y 1)
        let maps = [Map { title: "", width: 4, height: 4, values: &vals }];
        let scale = Scale::Log { min: 0.01, max: 1.0 };
        let fig = figure(&maps, &scale, "", "", 40);
        let l = layout(&maps, &scale, "", "", 40);
        assert_eq!(l.zoom[0], 10);
        let (px, py) = l.panels[0];
        for y in 0..40 {
            for x in 0..40 {
                let inside_nan = (10..20).contains(&x) && (10..20).contains(&y);
                let want = if inside_nan { BACKGROUND } else { viridis(1.0) };
                assert_eq!(fig.pixel(px + x, py + y), Some(want), "({x}, {y})");
            }
        }
        // The background is not a colour of the map, so NaN is never mistaken for a value.
        assert!((0..=100).all(|i| viridis(i as f64 / 100.0) != BACKGROUND));
    }

    #[test]
    fn figure_size_and_zoom() {
        // 32x32 at zoom 8 and 64x32 at zoom 4 give 256x256 and 256x128 panels; with 16-pixel
        // gaps and margins the figure is 16 + 256 + 16 + 256 + 16 = 560 wide. Height: margin 16,
        // caption 16 + 12, titles 16 + 6, panels 256, gap 20, bar 14, ticks 5 + 4, labels 16 + 8,
        // scale label 16, margin 16 = 421.
        let (a, b) = (constant(0.5, 32, 32), constant(0.5, 64, 32));
        let mut b = b;
        b[5 * 64 + 3] = 1.0;
        let mut a = a;
        a[7 * 32 + 30] = 1.0;
        let maps = [
            Map { title: "disk", width: 32, height: 32, values: &a },
            Map { title: "sphere", width: 64, height: 32, values: &b },
        ];
        let scale = Scale::Log { min: 1e-4, max: 1.0 };
        let fig = figure(&maps, &scale, "pixel (3, 4)", "density per sr", 256);
        assert_eq!((fig.width, fig.height), (560, 421));
        assert_eq!(fig.rgb.len(), 560 * 421 * 3);
        // The one top-valued pixel of each map is a zoom x zoom block: 64 + 16 pixels above the
        // colour bar (whose last column is also the top colour).
        let l = layout(&maps, &scale, "pixel (3, 4)", "density per sr", 256);
        assert_eq!(l.zoom, vec![8, 4]);
        let top = viridis(1.0);
        let count = |x0: u32, x1: u32| {
            (0..l.bar.1 - 1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| fig.pixel(x, y) == Some(top))
                .count()
        };
        assert_eq!(count(0, 280), 64);
        assert_eq!(count(280, 560), 16);
        assert_eq!(fig.pixel(l.panels[0].0 + 30 * 8, l.panels[0].1 + 7 * 8), Some(top));
        assert_eq!(fig.pixel(l.panels[1].0 + 3 * 4 + 3, l.panels[1].1 + 5 * 4 + 3), Some(top));
    }

    #[test]
    fn colour_bar_ends_and_ticks() {
        let vals = constant(1.0, 16, 8);
        let scales = [
            Scale::Log { min: 1e-4, max: 1.0 },
            Scale::Log { min: 2.0, max: 5.0 },
            Scale::Log { min: 3e-9, max: 7e3 },
            Scale::Linear { min: 0.0, max: 1.0 },
            Scale::Linear { min: -3.0, max: 250.0 },
        ];
        for scale in scales {
            let maps = [Map { title: "t", width: 16, height: 8, values: &vals }];
            let fig = figure(&maps, &scale, "caption", "label", 128);
            let l = layout(&maps, &scale, "caption", "label", 128);
            let (bx, by, bw, bh) = l.bar;
            assert!(by + bh < fig.height);
            for y in by..by + bh {
                assert_eq!(fig.pixel(bx, y), Some(viridis(0.0)), "{scale:?}");
                assert_eq!(fig.pixel(bx + bw - 1, y), Some(viridis(1.0)), "{scale:?}");
                assert_eq!(fig.pixel(bx - 1, y), Some(INK));
                assert_eq!(fig.pixel(bx + bw, y), Some(INK));
            }
            assert!(l.ticks.len() >= 3, "{scale:?}: {:?}", l.ticks);
            // Ticks inside the bar, increasing, labels inside the figure.
            assert!(l.ticks.windows(2).all(|w| w[0].0 < w[1].0));
            for (x, label) in &l.ticks {
                assert!((bx..bx + bw).contains(x));
                let half = text_width(label, l.tick_scale) / 2;
                assert!(*x >= half && x + half <= fig.width, "{label} at {x}");
                assert_eq!(fig.pixel(*x, by + bh + 2), Some(INK), "tick mark of {label}");
            }
        }
        let labels: Vec<String> = Scale::Log { min: 1e-4, max: 1.0 }.ticks().into_iter().map(|t| t.1).collect();
        assert_eq!(labels, ["1e-4", "1e-3", "1e-2", "1e-1", "1e0"]);
        // The power-of-ten tick sits where the colour of that value is.
        let s = Scale::Log { min: 1e-4, max: 1.0 };
        let l = layout(&[Map { title: "", width: 16, height: 8, values: &vals }], &s, "", "", 128);
        let (bx, _, bw, _) = l.bar;
        let x_1e2 = l.ticks.iter().find(|t| t.1 == "1e-2").expect("1e-2 tick").0;
        // Halfway along the bar, to the nearest column.
        assert!((x_1e2 as f64 - (bx as f64 + (bw - 1) as f64 * 0.5)).abs() <= 0.5, "{x_1e2} in {bx}+{bw}");
        let labels: Vec<String> = Scale::Linear { min: 0.0, max: 1.0 }.ticks().into_iter().map(|t| t.1).collect();
        assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
    }

    #[test]
    fn auto_scale_is_robust() {
        // 1..=10000 plus values that must not count: zeros, negatives, NaN, infinity.
        let mut v: Vec<f32> = (1..=10000).map(|i| i as f32).collect();
        v.extend([0.0, -5.0, f32::NAN, f32::INFINITY]);
        // Nearest rank: the 99.9th percentile of 10000 values is the 9990th, the 1st the 100th;
        // 100 > 9990 / 1e4.
        assert_eq!(Scale::auto(&[&v]), Scale::Log { min: 100.0, max: 9990.0 });
        // One firefly among 999 ones does not set the top; a constant map gets one decade.
        let mut f = vec![1.0f32; 999];
        f.push(1e9);
        assert_eq!(Scale::auto(&[&f]), Scale::Log { min: 0.1, max: 1.0 });
        // Four decades when the low percentile is below max / 1e4, over all maps together.
        let a: Vec<f32> = (0..1000).map(|i| 10f32.powf(-8.0 + 8.0 * i as f32 / 999.0)).collect();
        let b = vec![0.0f32; 10];
        match Scale::auto(&[&a, &b]) {
            Scale::Log { min, max } => {
                let want_max = a[998]; // rank ceil(0.999 * 1000) = 999
                assert_eq!(max, want_max);
                assert!((min / (want_max * 1e-4) - 1.0).abs() < 1e-6);
            }
            s => panic!("{s:?}"),
        }
        assert_eq!(Scale::auto(&[&[0.0, f32::NAN, -1.0]]), Scale::Linear { min: 0.0, max: 1.0 });
        assert_eq!(Scale::auto(&[]), Scale::Linear { min: 0.0, max: 1.0 });
    }

    #[test]
    fn text_stays_in_its_box() {
        let bg = [0, 0, 0];
        let (x, y, scale) = (10, 7, 2);
        let s = "Ag?~ 1e-2";
        let mut c = Canvas::new(200, 40, bg);
        c.text(x, y, s, [255, 255, 255], scale);
        let (w, h) = (text_width(s, scale), GLYPH * scale);
        let (mut n, mut first, mut last) = (0, u32::MAX, 0);
        for py in 0..c.height {
            for px in 0..c.width {
                if c.pixel(px, py) != Some(bg) {
                    n += 1;
                    let inside = (x as u32..x as u32 + w).contains(&px) && (y as u32..y as u32 + h).contains(&py);
                    assert!(inside, "pixel ({px}, {py}) outside the text box");
                    (first, last) = (first.min(px), last.max(px));
                }
            }
        }
        assert!(n > 100, "{n} pixels drawn");
        // The box is tight: ink from its first column to its last ('A' and '2' touch them).
        assert_eq!((first, last), (x as u32, x as u32 + w - 1));
        // Proportional: an 'i' is narrower than an 'M', a space narrower than both.
        assert!(text_width(" ", 1) < text_width("i", 1) && text_width("i", 1) < text_width("M", 1));
        assert_eq!(text_width("MM", 3), 2 * text_width("M", 3) + 3);
        // Unknown glyphs are drawn as '?'.
        let (mut a, mut b) = (Canvas::new(8, 8, bg), Canvas::new(8, 8, bg));
        a.text(0, 0, "é", [255; 3], 1);
        b.text(0, 0, "?", [255; 3], 1);
        assert_eq!(a, b);
        assert_ne!(a, Canvas::new(8, 8, bg));
        // Clipped at every edge without panicking.
        c.text(-30, -5, s, [9; 3], 3);
        c.text(190, 35, s, [9; 3], 3);
    }

    #[test]
    fn circle_outline_lies_at_radius() {
        let bg = [0, 0, 0];
        let (cx, cy, r) = (50.3f32, 41.7f32, 20.0f32);
        let mut c = Canvas::new(100, 90, bg);
        c.circle(cx, cy, r, [255, 0, 0], 1.0);
        let mut n = 0;
        for py in 0..c.height {
            for px in 0..c.width {
                if c.pixel(px, py) != Some(bg) {
                    n += 1;
                    let d = ((px as f32 + 0.5 - cx).powi(2) + (py as f32 + 0.5 - cy).powi(2)).sqrt();
                    assert!((d - r).abs() < 1.0, "pixel ({px}, {py}) at distance {d}");
                }
            }
        }
        // Closed: every direction crosses the outline (about 2 pi r pixels).
        for k in 0..360 {
            let a = (k as f32).to_radians();
            let (px, py) = ((cx + r * a.cos()).floor() as u32, (cy + r * a.sin()).floor() as u32);
            assert_ne!(c.pixel(px, py), Some(bg), "gap at {k} degrees");
        }
        assert!(n as f32 > 2.0 * std::f32::consts::PI * r);
        // Clipped circles (partly or wholly outside, huge) are fine.
        c.circle(-5.0, 3.0, 30.0, [0, 255, 0], 0.5);
        c.circle(1e4, 1e4, 3.0, [0, 255, 0], 1.0);
        c.circle(50.0, 45.0, 1e5, [0, 255, 0], 1.0);
    }

    #[test]
    fn marker_is_visible_on_any_background() {
        for bg in [[0, 0, 0], [255, 255, 255], viridis(0.0), viridis(1.0), [255, 0, 0]] {
            for colour in [[255, 0, 255], [255, 255, 255], [0, 0, 0]] {
                let mut c = Canvas::new(40, 40, bg);
                c.marker(20.5, 20.5, colour);
                let changed = c.rgb.chunks(3).filter(|p| *p != bg).count();
                // At least the white band differs from a black background: 4 arms of 3 x 11
                // pixels less their 9-pixel core = 96 (the black band from a white one: more).
                assert!(changed >= 96, "{colour:?} on {bg:?}: {changed} pixels");
                // Some of it contrasts strongly: a grey level at least 128 off the background's.
                let grey = |p: &[u8]| (p[0] as i32 * 299 + p[1] as i32 * 587 + p[2] as i32 * 114) / 1000;
                let contrast = c.rgb.chunks(3).map(|p| (grey(p) - grey(&bg)).abs()).max().unwrap_or(0);
                assert!(contrast >= 128, "{colour:?} on {bg:?}: contrast {contrast}");
                // Nothing beyond 14 pixels of the centre changes.
                for (i, p) in c.rgb.chunks(3).enumerate() {
                    let (px, py) = ((i % 40) as i64 - 20, (i / 40) as i64 - 20);
                    assert!(p == bg || px.abs().max(py.abs()) <= 14, "({px}, {py})");
                }
                // The marked pixel itself is left as it was.
                assert_eq!(c.pixel(20, 20), Some(bg));
            }
        }
    }

    #[test]
    fn blit_and_stack() {
        let mut a = Canvas::new(5, 4, [1, 2, 3]);
        a.set(0, 0, [9, 9, 9]);
        let mut c = Canvas::new(10, 10, [0; 3]);
        c.blit(&a, 7, -1);
        assert_eq!(c.pixel(7, 0), Some([1, 2, 3]));
        assert_eq!(c.pixel(9, 2), Some([1, 2, 3]));
        assert_eq!(c.pixel(6, 0), Some([0; 3]));
        assert_eq!(c.pixel(7, 3), Some([0; 3]));
        c.blit(&a, -4, 9);
        assert_eq!(c.pixel(0, 9), Some([1, 2, 3]));
        assert_eq!(c.pixel(1, 9), Some([0; 3]));
        let s = stack(&[a.clone(), Canvas::new(9, 2, [7; 3])], 3);
        assert_eq!((s.width, s.height), (9, 9));
        assert_eq!(s.pixel(2, 0), Some([9, 9, 9]));
        assert_eq!(s.pixel(0, 0), Some(BACKGROUND));
        assert_eq!(s.pixel(0, 7), Some([7; 3]));
        assert_eq!(s.pixel(4, 5), Some(BACKGROUND));
    }

    #[test]
    fn from_linear_rgb_tone_maps() {
        let c =
            Canvas::from_linear_rgb(2, 2, &[[0.0, 0.5, 1.0], [2.0, -1.0, f32::NAN], [0.25, 0.25, 0.25], [0.0; 3]], 1.0);
        // 0.5 * 2 = 1 -> 255; 0.25 * 2 = 0.5 -> sRGB 0.7354 -> 188.
        assert_eq!(c.pixel(0, 0), Some([0, 255, 255]));
        assert_eq!(c.pixel(1, 0), Some([255, 0, 0]));
        assert_eq!(c.pixel(0, 1), Some([188, 188, 188]));
    }

    #[test]
    fn write_png_round_trips_and_names_the_file_on_error() {
        let dir = std::env::temp_dir().join(format!("pathguide-figure-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let mut c = Canvas::new(13, 7, [10, 20, 30]);
        for i in 0..c.rgb.len() {
            c.rgb[i] = (i * 37 % 256) as u8;
        }
        let path = dir.join("x.png");
        c.write_png(&path).expect("write");
        let back = image::open(&path).expect("read").to_rgb8();
        assert_eq!((back.width(), back.height()), (13, 7));
        assert_eq!(back.into_raw(), c.rgb);
        let left: Vec<_> = std::fs::read_dir(&dir).expect("list").map(|e| e.expect("entry").file_name()).collect();
        assert_eq!(left, ["x.png"], "no temporary file left");
        let missing = dir.join("no-such-dir").join("y.png");
        let err = c.write_png(&missing).expect_err("missing directory");
        assert!(err.contains(&missing.display().to_string()), "{err}");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }

    /// An equal-area disk (NaN outside the unit disk) with a Gaussian blob, and a lat-long map;
    /// written to the temp dir as figure-example.png for a person to look at.
    #[test]
    fn example_figure() {
        let n = 64u32;
        let disk: Vec<f32> = (0..n * n)
            .map(|i| {
                let (x, y) = ((i % n) as f32 + 0.5, (i / n) as f32 + 0.5);
                let (u, v) = (2.0 * x / n as f32 - 1.0, 1.0 - 2.0 * y / n as f32);
                if u * u + v * v > 1.0 {
                    f32::NAN
                } else {
                    let d2 = (u - 0.3).powi(2) + (v - 0.2).powi(2);
                    5.0 * (-d2 / (2.0 * 0.1f32.powi(2))).exp() + 0.01 * (1.0 - u * u - v * v).max(0.0)
                }
            })
            .collect();
        let (w, h) = (128u32, 64u32);
        let latlong: Vec<f32> = (0..w * h)
            .map(|i| {
                let phi = ((i % w) as f32 + 0.5) / w as f32 * std::f32::consts::TAU;
                let theta = ((i / w) as f32 + 0.5) / h as f32 * std::f32::consts::PI;
                let c = theta.cos();
                if c < 0.0 {
                    0.0
                } else {
                    0.02 + 3.0 * (c * (phi - 1.0).cos().max(0.0)).powi(40)
                }
            })
            .collect();
        let maps = [
            Map { title: "incident radiance", width: n, height: n, values: &disk },
            Map { title: "lat-long", width: w, height: h, values: &latlong },
        ];
        let scale = Scale::auto(&[&disk, &latlong]);
        let top = figure(&maps, &scale, "pixel (120, 84): learnt radiance, spp 64", "density per sr", 256);
        let lin = Scale::Linear { min: 0.0, max: 5.0 };
        let bottom = figure(&maps, &lin, "the same, linear scale", "density per sr", 256);
        let fig = stack(&[top.clone(), bottom], 8);
        let path = std::env::temp_dir().join("figure-example.png");
        fig.write_png(&path).expect("write example");
        assert!(path.exists());
        assert_eq!(fig.width, top.width);

        // A spatial-cache picture: a rendered image, records as circles, the pixel marked.
        let (w, h) = (160u32, 120u32);
        let img: Vec<[f32; 3]> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32 / w as f32, (i / w) as f32 / h as f32);
                [0.2 + 0.6 * x, 0.3 * y, 0.5 - 0.4 * x * y]
            })
            .collect();
        let z = 3;
        let small = Canvas::from_linear_rgb(w, h, &img, 0.0);
        let mut c = small.upscale(z);
        assert_eq!((c.width, c.height), (3 * w, 3 * h));
        assert_eq!(c.pixel(3 * 17 + 2, 3 * 9 + 1), small.pixel(17, 9));
        let zf = z as f32;
        for k in 0..40 {
            let (x, y) = ((k * 37 % w as usize) as f32 + 0.5, (k * 53 % h as usize) as f32 + 0.5);
            c.disc(x * zf, y * zf, 2.0, [255, 255, 255], 1.0);
            c.circle(x * zf, y * zf, zf * (4.0 + (k % 7) as f32 * 3.0), [255, 255, 255], 0.6);
        }
        c.marker(80.5 * zf, 60.5 * zf, [255, 0, 255]);
        let (w, h) = (c.width, c.height);
        let mut framed = Canvas::new(w + 2 * MARGIN, h + 2 * MARGIN + 24, BACKGROUND);
        framed.text(MARGIN as i32, MARGIN as i32 - 4, "spatial cache: 40 records", INK, 2);
        framed.blit(&c, MARGIN as i32, MARGIN as i32 + 24);
        framed.write_png(&std::env::temp_dir().join("figure-cache-example.png")).expect("write cache example");
    }
}
