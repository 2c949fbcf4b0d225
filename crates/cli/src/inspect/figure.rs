//! The inspector's pictures: false-colour maps of directional distributions (an equal-area disk
//! of the hemisphere, a latitude-longitude map of the sphere), laid out side by side with titles,
//! a caption and one shared colour bar, and the canvas the spatial-cache picture is drawn on.
//!
//! Drawing is `plotters` on its bitmap backend, drawing into an RGB8 buffer: rectangles, circles,
//! text and the colour bar's axis (a plotters chart whose key points are the bar's ticks). Text
//! is DejaVu Sans, embedded (`assets/DejaVuSans.ttf`, its licence beside it) and rasterised by
//! plotters' `ab_glyph` feature, so no system font library is needed. `image` writes the PNG
//! and enlarges the path-traced preview.
//!
//! Kept here, because no crate decides them for us: which values the colours span
//! ([`Scale::auto`]: a robust percentile range, four decades at most), which ticks a log bar
//! gets ([`Scale::ticks`]), the integer zoom and the placement of the panels. The colour map is
//! the report's viridis ([`crate::report::colormap::viridis`]) so that the inspector's maps read
//! like the report's; pixels outside a map's domain (NaN) get the figure background
//! [`BACKGROUND`], which is not a viridis colour.
//!
//! Conventions: pixel `(x, y)` is column `x`, row `y`, row 0 at the top.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::element::BitMapElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use render::spectrum::linear_to_srgb;

use crate::report::colormap::viridis;

/// The background of figures and of NaN pixels (outside a map's domain): white.
pub const BACKGROUND: [u8; 3] = [255, 255, 255];
/// The colour of text, tick marks and the colour bar's frame: near black.
pub const INK: [u8; 3] = [25, 25, 25];
/// Height in pixels of a line of text (the font's size; glyphs with descenders stay inside it).
pub const LINE: u32 = 16;

/// The name the embedded font is registered under with plotters.
const FONT: &str = "pathguide-sans";
/// DejaVu Sans 2.37, unmodified (Bitstream Vera licence: assets/DejaVuSans-LICENSE.txt).
static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Space around a figure's content, and between its panels, in pixels.
const MARGIN: u32 = 16;
/// Height of the colour bar in pixels.
const BAR_HEIGHT: u32 = 14;
/// How far the colour bar is inset from the content's sides (at least).
const BAR_INSET: u32 = 24;
/// Length of a tick mark below the colour bar.
const TICK_LEN: u32 = 5;
/// Smallest horizontal gap between two tick labels.
const LABEL_GAP: u32 = 12;

/// A drawing area over a [`Canvas`], in pixels from its top-left corner.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// A plotters colour from 8-bit sRGB.
pub fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// The text style of figures: the embedded font at [`LINE`] pixels, in `colour`, anchored at
/// its top-left corner.
pub fn text_style(colour: [u8; 3]) -> TextStyle<'static> {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // The font is part of the binary: failing to parse it is a bug, not a user error.
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).ok().expect("the embedded font parses");
    });
    TextStyle {
        font: (FONT, LINE as f64).into_font(),
        color: rgb(colour).to_backend_color(),
        pos: Pos::new(HPos::Left, VPos::Top),
    }
}

/// How far below its anchor plotters' `ab_glyph` text must be drawn for its glyphs to start at
/// the anchor: at [`LINE`] pixels it puts the tops of the tallest glyphs 3 pixels above it
/// (`text_stays_in_its_line` measures this).
const TEXT_DROP: i32 = 3;

/// Draw `s` on `area` in `style` at `(x, y)`: with the style's anchor at the top, the line's
/// glyphs lie within [`LINE`] rows from `y`.
pub fn draw_text(area: &Area, s: &str, style: &TextStyle, (x, y): (i32, i32)) -> Result<(), String> {
    area.draw_text(s, style, (x, y + TEXT_DROP)).map_err(draw_error)
}

/// The width in pixels of `s` drawn in [`text_style`].
pub fn text_width(s: &str) -> u32 {
    if s.is_empty() {
        return 0;
    }
    text_style(INK).font.box_size(s).map_or(0, |(w, _)| w)
}

/// A drawing error as the one-line message the inspector reports.
pub fn draw_error(e: impl std::fmt::Display) -> String {
    format!("cannot draw the figure: {e}")
}

/// A picture of values on a regular grid, row-major, row 0 at the top. NaN marks pixels outside
/// the domain (drawn in the background colour, e.g. the corners around a disk).
#[derive(Clone, Copy, Debug)]
pub struct Map<'a> {
    /// The panel's title, drawn above it.
    pub title: &'a str,
    /// Columns of the grid.
    pub width: u32,
    /// Rows of the grid.
    pub height: u32,
    /// `width * height` values, row-major, row 0 at the top.
    pub values: &'a [f32],
}

impl Map<'_> {
    /// Draw the map in false colour under `scale` with its top-left corner at `(x, y)` of
    /// `area`, each value a `zoom`×`zoom` block (zoom 0 counts as 1); NaN pixels are left as
    /// they are (the figure's background).
    ///
    /// # Panics
    /// If `values` does not hold `width * height` values (a bug in the caller).
    fn draw(&self, area: &Area, (x, y): (u32, u32), scale: &Scale, zoom: u32) -> Result<(), String> {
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
        let z = zoom.max(1) as i32;
        for row in 0..self.height {
            for col in 0..self.width {
                if let Some(c) = scale.colour(self.values[(row * self.width + col) as usize]) {
                    let (x0, y0) = (x as i32 + col as i32 * z, y as i32 + row as i32 * z);
                    // The bitmap backend fills [x0, x1) × [y0, y1).
                    area.draw(&Rectangle::new([(x0, y0), (x0 + z, y0 + z)], rgb(c).filled())).map_err(draw_error)?;
                }
            }
        }
        Ok(())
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

/// An RGB8 picture, the buffer plotters draws into.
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
    // Read by the tests and by callers that check a picture.
    #[allow(dead_code)]
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// A plotters drawing area over the whole canvas (what is drawn on it lands in `rgb`).
    pub fn area(&mut self) -> Area<'_> {
        BitMapBackend::with_buffer(&mut self.rgb, (self.width, self.height)).into_drawing_area()
    }

    /// This canvas enlarged `zoom` times (0 counts as 1), each pixel a `zoom`×`zoom` block
    /// (nearest neighbour), e.g. to draw a small render before circles go on it.
    pub fn upscale(&self, zoom: u32) -> Canvas {
        let z = zoom.max(1);
        let (w, h) = (self.width * z, self.height * z);
        let small = image::RgbImage::from_raw(self.width, self.height, self.rgb.clone())
            .expect("a canvas holds 3 bytes per pixel");
        let big = image::imageops::resize(&small, w, h, image::imageops::FilterType::Nearest);
        Canvas { width: w, height: h, rgb: big.into_raw() }
    }

    /// Draw `other` with its top-left corner at `(x, y)` of this canvas. It must fit: plotters'
    /// bitmap backend misplaces a bitmap clipped at the right or bottom edge.
    pub fn blit(&mut self, other: &Canvas, x: i32, y: i32) -> Result<(), String> {
        let fits = x >= 0
            && y >= 0
            && x as u64 + other.width as u64 <= self.width as u64
            && y as u64 + other.height as u64 <= self.height as u64;
        if !fits {
            return Err(format!(
                "cannot draw a {}x{} picture at ({x}, {y}) of a {}x{} one",
                other.width, other.height, self.width, self.height
            ));
        }
        let element = BitMapElement::<_>::with_ref((x, y), (other.width, other.height), &other.rgb)
            .expect("a canvas holds 3 bytes per pixel");
        self.area().draw(&element).map_err(draw_error)
    }

    /// Draw `s` in [`text_style`] with its top-left corner at `(x, y)`.
    pub fn text(&mut self, x: i32, y: i32, s: &str, colour: [u8; 3]) -> Result<(), String> {
        draw_text(&self.area(), s, &text_style(colour), (x, y))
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

/// Where [`figure`] puts things (pixels in the figure).
#[derive(Clone, Debug, PartialEq)]
struct Layout {
    width: u32,
    height: u32,
    zoom: Vec<u32>,
    caption: (u32, u32),
    /// Per map: (x, y) of the title, and of the panel.
    titles: Vec<(u32, u32)>,
    panels: Vec<(u32, u32)>,
    /// The colour bar's rectangle (x, y, w, h), frame outside it.
    bar: (u32, u32, u32, u32),
    /// Kept ticks as (position t on the bar in [0, 1], label).
    ticks: Vec<(f64, String)>,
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
    // A title wider than its panel widens the panel's slot.
    let slots: Vec<u32> = maps.iter().zip(&sizes).map(|(m, s)| s.0.max(text_width(m.title))).collect();
    let panels_w = slots.iter().sum::<u32>() + MARGIN * (slots.len().saturating_sub(1) as u32);
    let panels_h = sizes.iter().map(|s| s.1).max().unwrap_or(0);

    // Ticks and their labels decide the bar's smallest width.
    let raw_ticks = scale.ticks();
    let label_w = raw_ticks.iter().map(|(_, l)| text_width(l)).max().unwrap_or(0);
    // The bar is inset by BAR_INSET on each side (the same in figures that get stacked),
    // more if the end labels, centred on the ends, would not fit in the margin.
    let pad = BAR_INSET.max((label_w / 2 + 4).saturating_sub(MARGIN));
    let min_bar = 4 * (label_w + LABEL_GAP);
    let content_w = panels_w.max(min_bar + 2 * pad).max(text_width(caption)).max(text_width(scale_label)).max(1);
    let width = content_w + 2 * MARGIN;

    let caption_pos = (MARGIN, MARGIN);
    let mut y = MARGIN + if caption.is_empty() { 0 } else { LINE + 12 };
    let title_y = y;
    if maps.iter().any(|m| !m.title.is_empty()) {
        y += LINE + 6;
    }
    let panel_y = y;
    let mut x = MARGIN + (content_w - panels_w) / 2;
    let mut titles = Vec::new();
    let mut panels = Vec::new();
    for ((m, s), slot) in maps.iter().zip(&sizes).zip(&slots) {
        titles.push((x + (slot - text_width(m.title)) / 2, title_y));
        panels.push((x + (slot - s.0) / 2, panel_y));
        x += slot + MARGIN;
    }
    y += panels_h + if maps.is_empty() { 0 } else { MARGIN + 4 };

    let bar_x = MARGIN + pad;
    let bar_w = content_w - 2 * pad;
    let bar = (bar_x, y, bar_w, BAR_HEIGHT);
    y += BAR_HEIGHT + TICK_LEN + 4 + LINE + 8;
    // Tick positions, then thin them to every k-th so that labels do not overlap.
    let cols: Vec<(f64, String)> = raw_ticks
        .into_iter()
        .filter_map(|(v, l)| {
            let t = scale.t(v);
            t.is_finite().then_some((t, l))
        })
        .collect();
    let span = bar_w.max(1) as f64 - 1.0;
    let mut k = 1;
    let ticks = loop {
        let kept: Vec<(f64, String)> = cols.iter().step_by(k).cloned().collect();
        let ok = kept.windows(2).all(|w| {
            let need = (text_width(&w[0].1) + text_width(&w[1].1)) as f64 / 2.0 + LABEL_GAP as f64;
            (w[1].0 - w[0].0) * span >= need
        });
        if ok || kept.len() <= 2 {
            break kept;
        }
        k += 1;
    };
    if !scale_label.is_empty() {
        y += LINE;
    }
    let height = y + MARGIN;
    Layout { width, height, zoom, caption: caption_pos, titles, panels, bar, ticks }
}

/// The colour bar of `l` on `root`: the gradient framed in ink, a tick mark and label at each of
/// `l.ticks`, and `scale_label` centred under them.
fn colour_bar(root: &Area, l: &Layout, scale_label: &str) -> Result<(), String> {
    let (bx, by, bw, bh) = l.bar;
    for i in 0..bw {
        let t = if bw > 1 { i as f64 / (bw - 1) as f64 } else { 0.0 };
        let x = (bx + i) as i32;
        root.draw(&Rectangle::new([(x, by as i32), (x + 1, (by + bh) as i32)], rgb(viridis(t)).filled()))
            .map_err(draw_error)?;
    }
    let frame = [(bx as i32 - 1, by as i32 - 1), ((bx + bw) as i32, (by + bh) as i32)];
    root.draw(&Rectangle::new(frame, rgb(INK).stroke_width(1))).map_err(draw_error)?;

    // Tick marks hang from the bar's frame, each labelled centred below it.
    let label_y = (by + bh + TICK_LEN + 4) as i32;
    for (t, label) in &l.ticks {
        let x = (bx as f64 + t * (bw - 1) as f64).round() as i32;
        let mark = [(x, (by + bh + 1) as i32), (x + 1, (by + bh + 1 + TICK_LEN) as i32)];
        root.draw(&Rectangle::new(mark, rgb(INK).filled())).map_err(draw_error)?;
        let centred = text_style(INK).pos(Pos::new(HPos::Center, VPos::Top));
        draw_text(root, label, &centred, (x, label_y))?;
    }
    let centre = (bx as f64 + bw as f64 / 2.0).round() as i32;
    let desc = text_style(INK).pos(Pos::new(HPos::Center, VPos::Top));
    draw_text(root, scale_label, &desc, (centre, label_y + (LINE + 8) as i32))
}

/// One figure: the maps side by side (each scaled up by an integer zoom so that its longer side
/// is about `panel_px`), a title above each, a caption line at the top, and one horizontal colour
/// bar for the shared scale at the bottom, with at least 3 tick labels (powers of ten for Log,
/// e.g. "1e-2") and `scale_label` (e.g. "density per sr") centred below it. White background,
/// 16-pixel margins, 16-pixel text. The figure (or a panel's slot) is widened, not the text cut
/// or shrunk, when a caption, title or label is longer.
///
/// # Panics
/// If a map's `values` does not hold `width * height` values (a bug in the caller).
pub fn figure(maps: &[Map], scale: &Scale, caption: &str, scale_label: &str, panel_px: u32) -> Result<Canvas, String> {
    let l = layout(maps, scale, caption, scale_label, panel_px);
    let mut c = Canvas::new(l.width, l.height, BACKGROUND);
    {
        let root = c.area();
        let text = |s: &str, (x, y): (u32, u32)| draw_text(&root, s, &text_style(INK), (x as i32, y as i32));
        text(caption, l.caption)?;
        for (i, m) in maps.iter().enumerate() {
            text(m.title, l.titles[i])?;
            m.draw(&root, l.panels[i], scale, l.zoom[i])?;
        }
        colour_bar(&root, &l, scale_label)?;
        root.present().map_err(draw_error)?;
    }
    Ok(c)
}

/// Several figures stacked vertically (e.g. the disk row above the lat-long row), each centred
/// horizontally, `gap` pixels apart, on [`BACKGROUND`].
pub fn stack(figures: &[Canvas], gap: u32) -> Result<Canvas, String> {
    let width = figures.iter().map(|f| f.width).max().unwrap_or(0);
    let height = figures.iter().map(|f| f.height).sum::<u32>() + gap * figures.len().saturating_sub(1) as u32;
    let mut c = Canvas::new(width, height, BACKGROUND);
    let mut y = 0;
    for f in figures {
        c.blit(f, ((width - f.width) / 2) as i32, y as i32)?;
        y += f.height + gap;
    }
    Ok(c)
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

    /// The bounding box (x0, y0, x1, y1), inclusive, of the pixels that differ from `bg`.
    fn ink_box(c: &Canvas, bg: [u8; 3]) -> Option<(u32, u32, u32, u32)> {
        let mut b: Option<(u32, u32, u32, u32)> = None;
        for y in 0..c.height {
            for x in 0..c.width {
                if c.pixel(x, y) != Some(bg) {
                    b = Some(b.map_or((x, y, x, y), |(x0, y0, x1, y1)| (x0.min(x), y0.min(y), x1.max(x), y1.max(y))));
                }
            }
        }
        b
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
            let fig = figure(&maps, &scale, "c", "s", 64).expect("figure");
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
        let fig = figure(&maps, &scale, "", "", 40).expect("figure");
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
        let fig = figure(&maps, &scale, "pixel (3, 4)", "density per sr", 256).expect("figure");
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
        // The caption and the titles are drawn: ink above the panels.
        let above = Canvas {
            width: fig.width,
            height: l.panels[0].1,
            rgb: fig.rgb[..3 * (fig.width * l.panels[0].1) as usize].to_vec(),
        };
        let (x0, y0, _, y1) = ink_box(&above, BACKGROUND).expect("text above the panels");
        assert!(x0 >= MARGIN - 1 && y0 >= MARGIN - 2 && y1 < l.panels[0].1, "{x0} {y0} {y1}");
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
            let fig = figure(&maps, &scale, "caption", "label", 128).expect("figure");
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
            assert!(l.ticks.windows(2).all(|w| w[0].0 < w[1].0));
            // Each tick mark hangs below the bar where the colour of its value is (to the
            // pixel the axis rounds to), and nowhere else does ink reach that far down.
            let row = by + bh + 3;
            let ink: Vec<u32> = (0..fig.width).filter(|&x| fig.pixel(x, row) == Some(INK)).collect();
            assert_eq!(ink.len(), l.ticks.len(), "{scale:?}: tick marks at {ink:?}, ticks {:?}", l.ticks);
            for ((t, label), x) in l.ticks.iter().zip(&ink) {
                let want = bx as f64 + t * (bw - 1) as f64;
                assert!((*x as f64 - want).abs() <= 1.0, "{scale:?}: tick {label} at {x}, colour at {want}");
            }
            // The labels are drawn below the marks, inside the figure.
            let below = Canvas {
                width: fig.width,
                height: fig.height - row - 2,
                rgb: fig.rgb[3 * (fig.width * (row + 2)) as usize..].to_vec(),
            };
            let (x0, _, x1, _) = ink_box(&below, BACKGROUND).expect("labels");
            assert!(x0 > 0 && x1 < fig.width - 1, "{scale:?}: labels from {x0} to {x1}");
        }
        let labels: Vec<String> = Scale::Log { min: 1e-4, max: 1.0 }.ticks().into_iter().map(|t| t.1).collect();
        assert_eq!(labels, ["1e-4", "1e-3", "1e-2", "1e-1", "1e0"]);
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
    fn text_stays_in_its_line() {
        let bg = [0, 0, 0];
        let (x, y) = (10, 7);
        // Capitals, a descender and a digit: the extremes of a line.
        let s = "Ag|y 1e-2";
        let mut c = Canvas::new(300, 40, bg);
        c.text(x, y, s, [255, 255, 255]).expect("text");
        let (x0, y0, x1, y1) = ink_box(&c, bg).expect("ink");
        let w = text_width(s);
        assert!(w > 40, "width {w}");
        // Inside the box text_width × LINE at (x, y), give or take the rasteriser's pixel of
        // anti-aliasing at the edges.
        assert!(x0 + 1 >= x as u32 && x1 <= x as u32 + w, "ink from {x0} to {x1}, box from {x} width {w}");
        assert!(y0 + 1 >= y as u32 && y1 <= y as u32 + LINE, "ink rows {y0}..={y1}, line from {y} height {LINE}");
        // Proportional: an 'i' is narrower than an 'M'; widths add up (to the rounding of each).
        assert!(2 * text_width("i") < text_width("M"), "{} {}", text_width("i"), text_width("M"));
        assert!(text_width("MM").abs_diff(2 * text_width("M")) <= 1);
        // Clipped at every edge without panicking.
        c.text(-30, -5, s, [9; 3]).expect("clipped text");
        c.text(290, 35, s, [9; 3]).expect("clipped text");
    }

    #[test]
    fn blit_and_stack() {
        let mut a = Canvas::new(5, 4, [1, 2, 3]);
        a.rgb[..3].copy_from_slice(&[9, 9, 9]);
        let mut c = Canvas::new(10, 10, [0; 3]);
        c.blit(&a, 5, 1).expect("blit");
        assert_eq!(c.pixel(5, 1), Some([9, 9, 9]));
        assert_eq!(c.pixel(9, 4), Some([1, 2, 3]));
        assert_eq!(c.pixel(4, 1), Some([0; 3]));
        assert_eq!(c.pixel(5, 5), Some([0; 3]));
        assert_eq!(c.pixel(5, 0), Some([0; 3]));
        // One that does not fit is refused, not misplaced.
        assert!(c.blit(&a, 7, 1).is_err() && c.blit(&a, -1, 0).is_err() && c.blit(&a, 0, 7).is_err());
        let s = stack(&[a.clone(), Canvas::new(9, 2, [7; 3])], 3).expect("stack");
        assert_eq!((s.width, s.height), (9, 9));
        assert_eq!(s.pixel(2, 0), Some([9, 9, 9]));
        assert_eq!(s.pixel(0, 0), Some(BACKGROUND));
        assert_eq!(s.pixel(0, 7), Some([7; 3]));
        assert_eq!(s.pixel(4, 5), Some(BACKGROUND));
    }

    #[test]
    fn upscale_makes_blocks() {
        let mut small = Canvas::new(7, 5, [0; 3]);
        for (i, v) in small.rgb.iter_mut().enumerate() {
            *v = (i * 41 % 256) as u8;
        }
        let big = small.upscale(3);
        assert_eq!((big.width, big.height), (21, 15));
        for y in 0..big.height {
            for x in 0..big.width {
                assert_eq!(big.pixel(x, y), small.pixel(x / 3, y / 3), "({x}, {y})");
            }
        }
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

    /// An equal-area disk (NaN outside the unit disk) with a Gaussian blob, and a lat-long map,
    /// on a log and a linear scale; written to the temp dir as figure-example.png for a person
    /// to look at.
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
        let top =
            figure(&maps, &scale, "pixel (120, 84): learnt radiance, spp 64", "density per sr", 256).expect("figure");
        let lin = Scale::Linear { min: 0.0, max: 5.0 };
        let bottom = figure(&maps, &lin, "the same, linear scale", "density per sr", 256).expect("figure");
        let fig = stack(&[top.clone(), bottom], 8).expect("stack");
        let path = std::env::temp_dir().join("figure-example.png");
        fig.write_png(&path).expect("write example");
        assert!(path.exists());
        assert_eq!(fig.width, top.width);
    }
}
