//! The `hdrfilm` film: size, reconstruction filter, deterministic accumulation, EXR/PNG output.
//!
//! Parameters of `hdrfilm`: `width` (768), `height` (576), `pixel_format` (`rgb`, `rgba`: only
//! RGB is written), `component_format` (`float16`/`float32`: always float32 here),
//! `file_format` (`openexr`), `crop_offset_x/y`, `crop_width/height` (refused unless they
//! cover the whole film), `sample_border` (false), `rfilter` (nested; default `gaussian`, as in
//! Mitsuba). Filters: `box` (radius 0.5), `tent` (`radius`, 1), `gaussian` (`stddev`, 0.5;
//! radius 4·stddev).
//!
//! Determinism: samples are splatted into per-tile buffers that are merged in a fixed order, so
//! the image never depends on the number of threads. A render pass sums its tiles into a film of
//! its own, and the passes' films are added to the image in pass order ([`Film::merge_film`]):
//! a pass is a self-contained unit that can be rendered elsewhere (on another machine, shipped as
//! [`Film::to_bytes`]) and merged in the same order with bit-identical sums.

use std::path::Path;

use crate::error::{Error, Result};
use crate::math::Vec2;
use crate::scene::properties::Properties;
use crate::spectrum::{linear_to_srgb, Rgb};

/// The film's reconstruction filter (Mitsuba's `rfilter`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Filter {
    /// `box`: radius 0.5, each sample counts only in its own pixel.
    Box,
    /// `tent` with the given radius.
    Tent {
        /// Radius in pixels.
        radius: f32,
    },
    /// `gaussian` with the given standard deviation (radius 4σ), Mitsuba's windowed form.
    Gaussian {
        /// Standard deviation in pixels.
        stddev: f32,
    },
}

impl Filter {
    /// Support radius in pixels.
    pub fn radius(&self) -> f32 {
        match *self {
            Filter::Box => 0.5,
            Filter::Tent { radius } => radius,
            Filter::Gaussian { stddev } => 4.0 * stddev,
        }
    }

    /// The 1D filter weight at offset `x` (the 2D filter is separable).
    #[inline]
    pub fn eval_1d(&self, x: f32) -> f32 {
        match *self {
            Filter::Box => {
                if x.abs() <= 0.5 {
                    1.0
                } else {
                    0.0
                }
            }
            Filter::Tent { radius } => (1.0 - x.abs() / radius).max(0.0),
            Filter::Gaussian { stddev } => {
                let alpha = -1.0 / (2.0 * stddev * stddev);
                let r = 4.0 * stddev;
                let bias = (alpha * r * r).exp();
                ((alpha * x * x).exp() - bias).max(0.0)
            }
        }
    }

    /// Build from an `<rfilter>` element.
    pub fn from_props(props: &Properties) -> Result<Filter> {
        let f = match props.plugin.as_str() {
            "box" => Filter::Box,
            "tent" => {
                let radius = props.float("radius", 1.0)?;
                if !(radius > 0.0 && radius < 64.0) {
                    return Err(props.error("radius", "must be in (0, 64)"));
                }
                Filter::Tent { radius }
            }
            "gaussian" => {
                let stddev = props.float("stddev", 0.5)?;
                if !(stddev > 0.0 && stddev < 16.0) {
                    return Err(props.error("stddev", "must be in (0, 16)"));
                }
                Filter::Gaussian { stddev }
            }
            other => return Err(props.plugin_error(format!("unsupported rfilter '{other}' (box, tent, gaussian)"))),
        };
        props.check_unused()?;
        Ok(f)
    }
}

/// Film size and filter as the scene declares them.
#[derive(Clone, Debug)]
pub struct FilmSpec {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Reconstruction filter.
    pub filter: Filter,
}

/// Largest accepted film side.
pub const MAX_FILM_SIDE: u32 = 1 << 15;

impl FilmSpec {
    /// Build from `<film type="hdrfilm">` and its optional nested `<rfilter>`.
    pub fn from_props(props: &Properties, rfilter: Option<&Properties>) -> Result<FilmSpec> {
        if props.plugin != "hdrfilm" {
            return Err(props.plugin_error("only the 'hdrfilm' film is supported"));
        }
        let width = props.int("width", 768)?;
        let height = props.int("height", 576)?;
        for (name, v) in [("width", width), ("height", height)] {
            if v < 1 || v > MAX_FILM_SIDE as i64 {
                return Err(props.error(name, format!("must be between 1 and {MAX_FILM_SIDE}, got {v}")));
            }
        }
        let pf = props.string("pixel_format", "rgb")?;
        if !matches!(pf.as_str(), "rgb" | "rgba" | "luminance" | "luminance_alpha" | "xyz" | "xyza") {
            return Err(props.error("pixel_format", format!("unknown pixel format '{pf}'")));
        }
        let cf = props.string("component_format", "float16")?;
        if !matches!(cf.as_str(), "float16" | "float32" | "uint32") {
            return Err(props.error("component_format", format!("unknown component format '{cf}'")));
        }
        let ff = props.string("file_format", "openexr")?;
        if !matches!(ff.as_str(), "openexr" | "exr") {
            return Err(props.error("file_format", format!("unsupported file format '{ff}' (openexr)")));
        }
        let cx = props.int("crop_offset_x", 0)?;
        let cy = props.int("crop_offset_y", 0)?;
        let cw = props.int("crop_width", width)?;
        let ch = props.int("crop_height", height)?;
        if cx != 0 || cy != 0 || cw != width || ch != height {
            return Err(props.plugin_error("crop windows are not supported"));
        }
        if props.bool("sample_border", false)? {
            return Err(props.error("sample_border", "sample_border=true is not supported"));
        }
        let filter = match rfilter {
            Some(r) => Filter::from_props(r)?,
            None => Filter::Gaussian { stddev: 0.5 },
        };
        props.check_unused()?;
        Ok(FilmSpec { width: width as u32, height: height as u32, filter })
    }
}

/// A rectangle of pixels with a filter margin, filled by one worker.
pub struct TileBuffer {
    /// Left pixel of the tile (without margin).
    pub x0: u32,
    /// Top pixel of the tile (without margin).
    pub y0: u32,
    /// Tile width (without margin).
    pub w: u32,
    /// Tile height (without margin).
    pub h: u32,
    margin: u32,
    /// Per pixel of the tile plus margin: weighted sums of r, g, b, the weight, and r², g², b².
    data: Vec<[f64; 7]>,
}

impl TileBuffer {
    /// A zeroed tile.
    pub fn new(x0: u32, y0: u32, w: u32, h: u32, filter: &Filter) -> TileBuffer {
        let margin = (filter.radius() - 0.5).ceil().max(0.0) as u32;
        let (bw, bh) = (w + 2 * margin, h + 2 * margin);
        TileBuffer { x0, y0, w, h, margin, data: vec![[0.0; 7]; (bw * bh) as usize] }
    }

    /// Splat a radiance sample at continuous film position `pos` (pixels) of a sample generated
    /// inside pixel (`px`, `py`) of this tile.
    #[inline]
    pub fn add(&mut self, filter: &Filter, pos: Vec2, value: Rgb) {
        let bw = self.w + 2 * self.margin;
        if let Filter::Box = filter {
            // The sample lies in its own pixel: no neighbours.
            // x + u can round up to x + 1 in f32 when u is just below 1: clamp to the tile.
            let ix =
                (pos.x.floor() as i64 - self.x0 as i64).clamp(0, self.w as i64 - 1) as usize + self.margin as usize;
            let iy =
                (pos.y.floor() as i64 - self.y0 as i64).clamp(0, self.h as i64 - 1) as usize + self.margin as usize;
            let d = &mut self.data[iy * bw as usize + ix];
            accumulate(d, 1.0, value);
            return;
        }
        let r = filter.radius();
        let lo_x = (pos.x - 0.5 - r).ceil() as i64;
        let hi_x = (pos.x - 0.5 + r).floor() as i64;
        let lo_y = (pos.y - 0.5 - r).ceil() as i64;
        let hi_y = (pos.y - 0.5 + r).floor() as i64;
        let ox = self.x0 as i64 - self.margin as i64;
        let oy = self.y0 as i64 - self.margin as i64;
        let bh = (self.h + 2 * self.margin) as i64;
        for y in lo_y..=hi_y {
            let ty = y - oy;
            if ty < 0 || ty >= bh {
                continue;
            }
            let wy = filter.eval_1d(y as f32 + 0.5 - pos.y);
            if wy == 0.0 {
                continue;
            }
            for x in lo_x..=hi_x {
                let tx = x - ox;
                if tx < 0 || tx >= bw as i64 {
                    continue;
                }
                let w = (wy * filter.eval_1d(x as f32 + 0.5 - pos.x)) as f64;
                if w == 0.0 {
                    continue;
                }
                accumulate(&mut self.data[ty as usize * bw as usize + tx as usize], w, value);
            }
        }
    }
}

#[inline]
fn accumulate(d: &mut [f64; 7], w: f64, v: Rgb) {
    let (r, g, b) = (v.x as f64, v.y as f64, v.z as f64);
    d[0] += w * r;
    d[1] += w * g;
    d[2] += w * b;
    d[3] += w;
    d[4] += w * r * r;
    d[5] += w * g * g;
    d[6] += w * b * b;
}

/// First bytes of [`Film::to_bytes`].
pub const FILM_MAGIC: &[u8; 8] = b"PGFILM\0\x01";

/// Bytes of [`Film::to_bytes`] before the sums.
const FILM_HEADER: usize = 24;

/// The accumulated image: weighted sums per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Reconstruction filter.
    pub filter: Filter,
    sums: Vec<[f64; 7]>,
}

impl Film {
    /// An empty film.
    pub fn new(spec: &FilmSpec) -> Film {
        Film {
            width: spec.width,
            height: spec.height,
            filter: spec.filter,
            sums: vec![[0.0; 7]; (spec.width * spec.height) as usize],
        }
    }

    /// Add a tile's sums into the film (callers merge tiles in a fixed order).
    pub fn merge(&mut self, tile: &TileBuffer) {
        let bw = tile.w + 2 * tile.margin;
        let bh = tile.h + 2 * tile.margin;
        for ty in 0..bh {
            let y = tile.y0 as i64 + ty as i64 - tile.margin as i64;
            if y < 0 || y >= self.height as i64 {
                continue;
            }
            for tx in 0..bw {
                let x = tile.x0 as i64 + tx as i64 - tile.margin as i64;
                if x < 0 || x >= self.width as i64 {
                    continue;
                }
                let s = tile.data[(ty * bw + tx) as usize];
                let d = &mut self.sums[y as usize * self.width as usize + x as usize];
                for (dc, sc) in d.iter_mut().zip(s) {
                    *dc += sc;
                }
            }
        }
    }

    /// Add another film's sums, pixel by pixel (`self += other`). Floating-point addition is not
    /// associative: the result depends on the order films are merged in, so callers merge in a
    /// fixed order (render passes in sample order).
    pub fn merge_film(&mut self, other: &Film) -> Result<()> {
        if (self.width, self.height) != (other.width, other.height) {
            return Err(Error::msg(format!(
                "cannot merge a {}x{} film into a {}x{} one",
                other.width, other.height, self.width, self.height
            )));
        }
        for (d, s) in self.sums.iter_mut().zip(&other.sums) {
            for (dc, sc) in d.iter_mut().zip(s) {
                *dc += sc;
            }
        }
        Ok(())
    }

    /// The film's exact state as bytes (little-endian): [`FILM_MAGIC`], width and height (u32),
    /// the filter (a u32 tag: 0 box, 1 tent, 2 gaussian, and its f32 parameter), then the seven
    /// f64 sums of every pixel, row-major. [`Film::from_bytes`] reads it back bit for bit.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(FILM_HEADER + self.sums.len() * 56);
        out.extend_from_slice(FILM_MAGIC);
        out.extend_from_slice(&self.width.to_le_bytes());
        out.extend_from_slice(&self.height.to_le_bytes());
        let (tag, param) = match self.filter {
            Filter::Box => (0u32, 0.0f32),
            Filter::Tent { radius } => (1, radius),
            Filter::Gaussian { stddev } => (2, stddev),
        };
        out.extend_from_slice(&tag.to_le_bytes());
        out.extend_from_slice(&param.to_le_bytes());
        for s in &self.sums {
            for v in s {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// Read a film written by [`Film::to_bytes`]; damaged or truncated bytes are refused.
    pub fn from_bytes(bytes: &[u8]) -> Result<Film> {
        let bad = |m: &str| Error::msg(format!("not a pathguide film: {m}"));
        if bytes.len() < FILM_HEADER || &bytes[..8] != FILM_MAGIC {
            return Err(bad("bad magic or truncated header"));
        }
        let word = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        let (width, height, tag) = (word(8), word(12), word(16));
        let param = f32::from_bits(word(20));
        if width == 0 || height == 0 || width > MAX_FILM_SIDE || height > MAX_FILM_SIDE {
            return Err(bad(&format!("size {width}x{height}")));
        }
        let filter = match tag {
            0 => Filter::Box,
            1 => Filter::Tent { radius: param },
            2 => Filter::Gaussian { stddev: param },
            _ => return Err(bad(&format!("unknown filter tag {tag}"))),
        };
        let pixels = width as usize * height as usize;
        if bytes.len() != FILM_HEADER + pixels * 56 {
            return Err(bad(&format!("{} bytes for a {width}x{height} film", bytes.len())));
        }
        let sums = bytes[FILM_HEADER..]
            .chunks_exact(56)
            .map(|p| {
                let mut s = [0.0f64; 7];
                for (c, v) in s.iter_mut().zip(p.chunks_exact(8)) {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(v);
                    *c = f64::from_le_bytes(b);
                }
                s
            })
            .collect();
        Ok(Film { width, height, filter, sums })
    }

    /// The developed image (weighted means), row-major from the top-left pixel.
    pub fn develop(&self) -> Image {
        let data = self
            .sums
            .iter()
            .map(|s| {
                if s[3] > 0.0 {
                    Rgb::new((s[0] / s[3]) as f32, (s[1] / s[3]) as f32, (s[2] / s[3]) as f32)
                } else {
                    Rgb::ZERO
                }
            })
            .collect();
        Image { width: self.width, height: self.height, data }
    }

    /// Per-pixel variance of the developed pixel value, (E[L²] − E[L]²)/n per channel with n the
    /// summed filter weight (exact for the box filter, an approximation for wider filters).
    pub fn develop_variance(&self) -> Image {
        let data = self
            .sums
            .iter()
            .map(|s| {
                if s[3] > 0.0 {
                    let n = s[3];
                    let var = |c: usize| (((s[4 + c] / n) - (s[c] / n) * (s[c] / n)).max(0.0) / n) as f32;
                    Rgb::new(var(0), var(1), var(2))
                } else {
                    Rgb::ZERO
                }
            })
            .collect();
        Image { width: self.width, height: self.height, data }
    }
}

/// A linear RGB float image, row-major from the top-left pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixels.
    pub data: Vec<Rgb>,
}

impl Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Image {
        Image { width, height, data: vec![Rgb::ZERO; (width * height) as usize] }
    }

    /// Mean over pixels, per channel (f64 accumulation).
    pub fn mean(&self) -> [f64; 3] {
        let mut m = [0.0f64; 3];
        for p in &self.data {
            m[0] += p.x as f64;
            m[1] += p.y as f64;
            m[2] += p.z as f64;
        }
        let n = self.data.len().max(1) as f64;
        [m[0] / n, m[1] / n, m[2] / n]
    }

    /// Read an OpenEXR file's RGB channels (A and others ignored; Y alone is broadcast), with the
    /// same reader the textures use.
    pub fn read_exr(path: &Path) -> Result<Image> {
        let img = crate::texture::image_io::read_exr(path)?;
        Ok(Image { width: img.width, height: img.height, data: img.data })
    }

    /// Write float32 linear RGB OpenEXR, atomically (temporary file, then rename).
    pub fn write_exr(&self, path: &Path) -> Result<()> {
        use exr::prelude::WritableImage;
        let tmp = temp_path(path);
        let (w, h) = (self.width as usize, self.height as usize);
        let data = &self.data;
        let channels = exr::prelude::SpecificChannels::rgb(|pos: exr::prelude::Vec2<usize>| {
            let p = data[pos.y() * w + pos.x()];
            (p.x, p.y, p.z)
        });
        let image = exr::image::Image::from_channels((w, h), channels);
        // Sequential compression writes the chunks in order, so the same image gives the same
        // bytes (parallel compression writes them in completion order).
        image
            .write()
            .non_parallel()
            .to_file(&tmp)
            .map_err(|e| Error::in_file(path, format!("cannot write EXR: {e}")))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::in_file(path, format!("cannot write: {e}")))
    }

    /// Write a tone-mapped (clamped, sRGB-encoded) 8-bit PNG preview, atomically.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let mut buf = Vec::with_capacity(self.data.len() * 3);
        for p in &self.data {
            for v in [p.x, p.y, p.z] {
                let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
                buf.push((linear_to_srgb(v) * 255.0 + 0.5) as u8);
            }
        }
        let tmp = temp_path(path);
        image::save_buffer_with_format(
            &tmp,
            &buf,
            self.width,
            self.height,
            image::ColorType::Rgb8,
            image::ImageFormat::Png,
        )
        .map_err(|e| Error::in_file(path, format!("cannot write PNG: {e}")))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::in_file(path, format!("cannot write: {e}")))
    }
}

fn temp_path(path: &Path) -> std::path::PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_are_normalisable_and_local() {
        for f in [Filter::Box, Filter::Tent { radius: 1.0 }, Filter::Gaussian { stddev: 0.5 }] {
            assert!(f.eval_1d(0.0) > 0.0);
            assert_eq!(f.eval_1d(f.radius() + 1e-3), 0.0);
            assert!(f.eval_1d(0.3) <= f.eval_1d(0.0));
        }
    }

    #[test]
    fn box_filter_averages_samples_of_a_pixel() {
        let spec = FilmSpec { width: 4, height: 3, filter: Filter::Box };
        let mut film = Film::new(&spec);
        let mut tile = TileBuffer::new(0, 0, 4, 3, &spec.filter);
        tile.add(&spec.filter, Vec2::new(1.2, 2.7), Rgb::new(1.0, 2.0, 3.0));
        tile.add(&spec.filter, Vec2::new(1.9, 2.1), Rgb::new(3.0, 2.0, 1.0));
        film.merge(&tile);
        let img = film.develop();
        assert_eq!(img.data[2 * 4 + 1], Rgb::new(2.0, 2.0, 2.0));
        assert_eq!(img.data[0], Rgb::ZERO);
    }

    #[test]
    fn box_filter_keeps_rounded_up_positions_in_their_pixel() {
        let spec = FilmSpec { width: 256, height: 1, filter: Filter::Box };
        let mut film = Film::new(&spec);
        let mut tile = TileBuffer::new(240, 0, 16, 1, &spec.filter);
        // 255 + (1 − 2⁻²⁴) rounds to 256.0 in f32.
        let pos = Vec2::new(255.0 + (1.0 - 1.0 / 16_777_216.0), 0.5);
        assert_eq!(pos.x, 256.0);
        tile.add(&spec.filter, pos, Rgb::ONE);
        film.merge(&tile);
        assert_eq!(film.develop().data[255], Rgb::ONE);
    }

    #[test]
    fn gaussian_filter_reaches_across_tiles() {
        let spec = FilmSpec { width: 4, height: 1, filter: Filter::Gaussian { stddev: 0.5 } };
        let mut film = Film::new(&spec);
        let mut left = TileBuffer::new(0, 0, 2, 1, &spec.filter);
        left.add(&spec.filter, Vec2::new(1.9, 0.5), Rgb::ONE);
        film.merge(&left);
        let img = film.develop();
        // The sample near the tile border also lands in pixel 2 (right tile).
        assert!(img.data[2].x > 0.0);
        assert_eq!(img.data[2], Rgb::ONE);
    }

    /// A film with distinct, non-trivial sums in every pixel (a Gaussian filter spreads each
    /// sample over its neighbours).
    fn splatted_film(seed: u64) -> Film {
        let spec = FilmSpec { width: 5, height: 3, filter: Filter::Gaussian { stddev: 0.5 } };
        let mut film = Film::new(&spec);
        let mut tile = TileBuffer::new(0, 0, 5, 3, &spec.filter);
        let mut s = crate::sampler::Sampler::for_pixel_sample(seed, 0, 0);
        for _ in 0..40 {
            let pos = Vec2::new(s.next_1d() * 5.0, s.next_1d() * 3.0);
            tile.add(&spec.filter, pos, Rgb::new(s.next_1d(), 10.0 * s.next_1d(), 0.1 * s.next_1d()));
        }
        film.merge(&tile);
        film
    }

    #[test]
    fn film_bytes_round_trip_bit_for_bit() {
        let film = splatted_film(1);
        let back = Film::from_bytes(&film.to_bytes()).unwrap();
        assert_eq!(back.sums.len(), film.sums.len());
        for (a, b) in back.sums.iter().zip(&film.sums) {
            for (x, y) in a.iter().zip(b) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
        }
        assert_eq!(back.filter, film.filter);
        let bytes = film.to_bytes();
        assert!(Film::from_bytes(&bytes[..bytes.len() - 1]).is_err());
        assert!(Film::from_bytes(b"PGCACHE\0rest-of-a-cache-file").is_err());
    }

    #[test]
    fn merging_films_adds_their_sums_in_order() {
        let (a, b) = (splatted_film(1), splatted_film(2));
        let mut merged = a.clone();
        merged.merge_film(&b).unwrap();
        for ((m, x), y) in merged.sums.iter().zip(&a.sums).zip(&b.sums) {
            for c in 0..7 {
                assert_eq!(m[c].to_bits(), (x[c] + y[c]).to_bits());
            }
        }
        let other = Film::new(&FilmSpec { width: 4, height: 3, filter: Filter::Box });
        assert!(merged.merge_film(&other).is_err());
    }

    #[test]
    fn exr_round_trip() {
        let dir = std::env::temp_dir().join(format!("pathguide-film-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.exr");
        let mut img = Image::new(3, 2);
        img.data[4] = Rgb::new(0.25, 1.5, 1e3);
        img.write_exr(&path).unwrap();
        let back = Image::read_exr(&path).unwrap();
        assert_eq!(back, img);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The same image gives the same file, byte for byte: `cmp` of two renders is a valid test
    /// of determinism (parallel compression would write the chunks in completion order).
    #[test]
    fn the_same_image_writes_the_same_bytes() {
        let mut img = Image::new(97, 300);
        for (i, p) in img.data.iter_mut().enumerate() {
            *p = crate::math::Vec3::new((i % 7) as f32, (i % 13) as f32 * 0.1, (i as f32).sin());
        }
        let dir = std::env::temp_dir().join(format!("pathguide-exr-bytes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = dir.join("a.exr");
        img.write_exr(&first).unwrap();
        let reference = std::fs::read(&first).unwrap();
        for k in 0..8 {
            let f = dir.join(format!("b{k}.exr"));
            img.write_exr(&f).unwrap();
            assert!(std::fs::read(&f).unwrap() == reference, "write {k} differs");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
