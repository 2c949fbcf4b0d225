//! Bitmap texture (`bitmap`), with Mitsuba 3's meaning.
//!
//! | Parameter     | Type      | Meaning |
//! |---------------|-----------|---------|
//! | `filename`    | string    | Image file (PNG, JPEG, OpenEXR, Radiance HDR, TGA, BMP), relative to the folder of the XML file that names it (absolute paths are used as given). Required. |
//! | `filter_type` | string    | `bilinear` (default): bilinear interpolation between texel centres; `nearest`: the texel containing the point. |
//! | `wrap_mode`   | string    | Lookups outside [0,1]: `repeat` (default) tiles, `mirror` reflects at every edge, `clamp` repeats the edge texels. |
//! | `raw`         | boolean   | Disable the sRGB-to-linear decoding of 8/16-bit images (for normal maps and other non-colour data). Float images (EXR, HDR) are always linear. Default `false`. |
//! | `to_uv`       | transform | Affine map applied to the surface uv before the lookup; of a 4×4 matrix the upper-left 2×2 block and the translation (first two rows of the last column) are used, as Mitsuba does. Default identity. |
//! | `format`      | string    | Storage precision in Mitsuba (`auto`, `variant`, `float16`, `uint8`); accepted and validated, data is always kept as f32 here. |
//! | `accel`       | boolean   | GPU texture units in Mitsuba; accepted and ignored. |
//!
//! Lookup convention (Mitsuba's `dr::Texture`): uv (0,0) is the top-left corner of the image (the
//! first row of the file), u runs along the columns and v down the rows — the texture does not flip
//! v (Mitsuba's OBJ loader flips the file's v instead). A bilinear lookup takes
//! `(x, y) = uv · (width, height) − 0.5` and interpolates the four texels around it, so texel
//! centres sit at `(i + 0.5)/width`; a nearest lookup takes texel `floor(uv · (width, height))`.
//! Images smaller than 2×2 are padded by replicating their last row/column, as Mitsuba does.
//!
//! `eval_1` of an RGB image is the luminance of the interpolated colour (Mitsuba's `eval_1`), of a
//! grey image the grey value; `mean` is the mean texel colour.

use std::path::{Path, PathBuf};

use super::image_io::{load_image, RgbImage};
use super::UvTransform;
use crate::error::Result;
use crate::math::Vec2;
use crate::scene::properties::Properties;
use crate::spectrum::{luminance, Rgb};

/// How texels are interpolated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FilterType {
    /// Bilinear interpolation between the four nearest texel centres.
    Bilinear,
    /// The texel containing the lookup point.
    Nearest,
}

/// How lookups outside [0,1]² are mapped back into the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WrapMode {
    /// Tile the image.
    Repeat,
    /// Reflect the image at every edge.
    Mirror,
    /// Repeat the edge texels.
    Clamp,
}

/// An image texture.
#[derive(Clone, Debug)]
pub struct BitmapTexture {
    width: usize,
    height: usize,
    data: Vec<Rgb>,
    grey: bool,
    filter: FilterType,
    wrap: WrapMode,
    to_uv: UvTransform,
    mean: Rgb,
    path: PathBuf,
}

impl BitmapTexture {
    /// A texture over an already decoded (linear) image.
    pub fn new(mut image: RgbImage, filter: FilterType, wrap: WrapMode, to_uv: UvTransform) -> BitmapTexture {
        image.pad_to(2, 2);
        let n = image.data.len().max(1) as f64;
        let sum = image.data.iter().fold([0f64; 3], |a, p| [a[0] + p.x as f64, a[1] + p.y as f64, a[2] + p.z as f64]);
        let mean = Rgb::new((sum[0] / n) as f32, (sum[1] / n) as f32, (sum[2] / n) as f32);
        BitmapTexture {
            width: image.width as usize,
            height: image.height as usize,
            data: image.data,
            grey: image.grey,
            filter,
            wrap,
            to_uv,
            mean,
            path: PathBuf::new(),
        }
    }

    /// Build from a `<texture type="bitmap">` element.
    pub fn from_props(props: &Properties) -> Result<BitmapTexture> {
        let filename =
            props.string_opt("filename")?.ok_or_else(|| props.plugin_error("the 'filename' parameter is required"))?;
        let filter = match props.string("filter_type", "bilinear")?.as_str() {
            "bilinear" => FilterType::Bilinear,
            "nearest" => FilterType::Nearest,
            other => {
                return Err(props.error(
                    "filter_type",
                    format!("invalid filter type \"{other}\", must be \"nearest\" or \"bilinear\""),
                ))
            }
        };
        let wrap = match props.string("wrap_mode", "repeat")?.as_str() {
            "repeat" => WrapMode::Repeat,
            "mirror" => WrapMode::Mirror,
            "clamp" => WrapMode::Clamp,
            other => {
                return Err(props.error(
                    "wrap_mode",
                    format!("invalid wrap mode \"{other}\", must be \"repeat\", \"mirror\" or \"clamp\""),
                ))
            }
        };
        match props.string("format", "auto")?.as_str() {
            "auto" | "variant" | "float16" | "fp16" | "uint8" => {}
            other => {
                return Err(props.error(
                    "format",
                    format!("invalid format \"{other}\", must be \"auto\", \"variant\", \"float16\" or \"uint8\""),
                ))
            }
        }
        let _ = props.bool("accel", true)?;
        let raw = props.bool("raw", false)?;
        let to_uv = UvTransform::from_mat4(&props.transform("to_uv")?);
        let path = resolve_path(props, &filename);
        let image = load_image(&path, raw).map_err(|e| props.error("filename", e.to_string()))?;
        let mut tex = BitmapTexture::new(image, filter, wrap, to_uv);
        tex.path = path;
        Ok(tex)
    }

    /// The image file this texture was loaded from (empty for in-memory images).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Resolution (after padding to at least 2×2).
    pub fn resolution(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// True for a single-channel image.
    pub fn is_grey(&self) -> bool {
        self.grey
    }

    /// The texel at integer coordinates, wrapped by the wrap mode.
    #[inline]
    fn texel(&self, x: i64, y: i64) -> Rgb {
        let x = wrap(x, self.width as i64, self.wrap);
        let y = wrap(y, self.height as i64, self.wrap);
        self.data[y * self.width + x]
    }

    /// The colour at surface uv `uv` (before `to_uv`).
    pub fn eval(&self, uv: Vec2) -> Rgb {
        let uv = self.to_uv.apply(uv);
        if !uv.is_finite() {
            return Rgb::ZERO;
        }
        let (w, h) = (self.width as f64, self.height as f64);
        match self.filter {
            FilterType::Nearest => {
                let x = (uv.x as f64 * w).floor() as i64;
                let y = (uv.y as f64 * h).floor() as i64;
                self.texel(x, y)
            }
            FilterType::Bilinear => {
                let px = uv.x as f64 * w - 0.5;
                let py = uv.y as f64 * h - 0.5;
                let (x0, y0) = (px.floor(), py.floor());
                let (fx, fy) = ((px - x0) as f32, (py - y0) as f32);
                let (x0, y0) = (x0 as i64, y0 as i64);
                let c00 = self.texel(x0, y0);
                let c10 = self.texel(x0 + 1, y0);
                let c01 = self.texel(x0, y0 + 1);
                let c11 = self.texel(x0 + 1, y0 + 1);
                let c0 = c00 * (1.0 - fx) + c10 * fx;
                let c1 = c01 * (1.0 - fx) + c11 * fx;
                c0 * (1.0 - fy) + c1 * fy
            }
        }
    }

    /// A scalar at `uv`: the grey value, or the luminance of the colour (Mitsuba's `eval_1`).
    pub fn eval_1(&self, uv: Vec2) -> f32 {
        let c = self.eval(uv);
        if self.grey {
            c.x
        } else {
            luminance(c)
        }
    }

    /// The smallest and largest value [`BitmapTexture::eval_1`] can return: over the texels,
    /// which the bilinear filter only interpolates.
    pub fn range_1(&self) -> (f32, f32) {
        let scalar = |c: &Rgb| if self.grey { c.x } else { luminance(*c) };
        self.data.iter().map(scalar).fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
    }

    /// The mean texel colour.
    pub fn mean(&self) -> Rgb {
        self.mean
    }
}

/// Resolve a file name given in a scene file: relative to the folder of the XML file.
pub(crate) fn resolve_path(props: &Properties, filename: &str) -> PathBuf {
    let p = Path::new(filename);
    if p.is_absolute() {
        return p.to_path_buf();
    }
    match props.location.file.as_ref().and_then(|f| f.parent()) {
        Some(dir) => dir.join(p),
        None => p.to_path_buf(),
    }
}

/// Map an integer texel coordinate into `[0, n)` (Dr.Jit's `tex_wrap`).
#[inline]
fn wrap(i: i64, n: i64, mode: WrapMode) -> usize {
    let r = match mode {
        WrapMode::Clamp => i.clamp(0, n - 1),
        WrapMode::Repeat => i.rem_euclid(n),
        WrapMode::Mirror => {
            let period = i.div_euclid(n);
            let m = i.rem_euclid(n);
            if period.rem_euclid(2) == 0 {
                m
            } else {
                n - 1 - m
            }
        }
    };
    r as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Location;
    use crate::math::Mat4;
    use crate::scene::properties::Value;
    use crate::texture::image_io::tests::scratch_dir;
    use crate::texture::Texture;

    /// 3 wide × 2 high, distinct channels: texel (x, y) = (x + 10y, 2x, y).
    fn image() -> RgbImage {
        let mut data = Vec::new();
        for y in 0..2 {
            for x in 0..3 {
                data.push(Rgb::new(x as f32 + 10.0 * y as f32, 2.0 * x as f32, y as f32));
            }
        }
        RgbImage { width: 3, height: 2, data, grey: false }
    }
    fn t(x: i64, y: i64) -> Rgb {
        Rgb::new(x as f32 + 10.0 * y as f32, 2.0 * x as f32, y as f32)
    }
    fn close(a: Rgb, b: Rgb) -> bool {
        (a - b).abs().max_element() < 1e-5
    }

    #[test]
    fn bilinear_at_known_points() {
        let tex = BitmapTexture::new(image(), FilterType::Bilinear, WrapMode::Repeat, UvTransform::IDENTITY);
        // Texel centres: u = (x + 0.5)/3, v = (y + 0.5)/2 give the texel itself.
        for y in 0..2 {
            for x in 0..3 {
                let uv = Vec2::new((x as f32 + 0.5) / 3.0, (y as f32 + 0.5) / 2.0);
                assert!(close(tex.eval(uv), t(x, y)), "centre {x},{y}: {:?}", tex.eval(uv));
            }
        }
        // Halfway between texels (0,0),(1,0),(0,1),(1,1): uv = (1/3, 1/2) → average of the four.
        let avg = (t(0, 0) + t(1, 0) + t(0, 1) + t(1, 1)) * 0.25;
        assert!(close(tex.eval(Vec2::new(1.0 / 3.0, 0.5)), avg));
        // uv = (0.25, 0.4): px = 0.25, py = 0.3 → weights fx = 0.25, fy = 0.3 over texels x 0..1, y 0..1.
        let e = (t(0, 0) * 0.75 + t(1, 0) * 0.25) * 0.7 + (t(0, 1) * 0.75 + t(1, 1) * 0.25) * 0.3;
        assert!(close(tex.eval(Vec2::new(0.25, 0.4)), e), "{:?} vs {e:?}", tex.eval(Vec2::new(0.25, 0.4)));
        // At uv = (0,0) with repeat: px = py = −0.5 → the four corner texels (2,1),(0,1),(2,0),(0,0) equally.
        let corner = (t(2, 1) + t(0, 1) + t(2, 0) + t(0, 0)) * 0.25;
        assert!(close(tex.eval(Vec2::ZERO), corner));
        // v is not flipped: small v is the first (top) row.
        assert!(close(tex.eval(Vec2::new(0.5, 0.25)), t(1, 0)));
    }

    #[test]
    fn nearest_lookups() {
        let tex = BitmapTexture::new(image(), FilterType::Nearest, WrapMode::Repeat, UvTransform::IDENTITY);
        assert_eq!(tex.eval(Vec2::new(0.0, 0.0)), t(0, 0));
        assert_eq!(tex.eval(Vec2::new(0.34, 0.49)), t(1, 0));
        assert_eq!(tex.eval(Vec2::new(0.999, 0.5)), t(2, 1));
        assert_eq!(tex.eval(Vec2::new(0.66, 0.51)), t(1, 1));
    }

    #[test]
    fn wrap_modes() {
        let mk = |w| BitmapTexture::new(image(), FilterType::Nearest, w, UvTransform::IDENTITY);
        let (rep, mir, cla) = (mk(WrapMode::Repeat), mk(WrapMode::Mirror), mk(WrapMode::Clamp));
        // u = −0.1 → texel column −1; u = 1.1 → column 3; u = 1.5 → column 4; u = 2.1 → column 6.
        let v = 0.25; // row 0
        let cases = [(-0.1f32, (2, 0, 0)), (1.1, (0, 2, 2)), (1.5, (1, 1, 2)), (2.1, (0, 0, 2)), (-1.2, (2, 2, 0))];
        for (u, (r, m, c)) in cases {
            let uv = Vec2::new(u, v);
            assert_eq!(rep.eval(uv), t(r, 0), "repeat u={u}");
            assert_eq!(mir.eval(uv), t(m, 0), "mirror u={u}");
            assert_eq!(cla.eval(uv), t(c, 0), "clamp u={u}");
        }
        // Rows: v = −0.25 → row −1: repeat → 1, mirror → 0, clamp → 0.
        let uv = Vec2::new(0.1, -0.25);
        assert_eq!((rep.eval(uv), mir.eval(uv), cla.eval(uv)), (t(0, 1), t(0, 0), t(0, 0)));
        // Bilinear + clamp at the corner gives the corner texel.
        let b = BitmapTexture::new(image(), FilterType::Bilinear, WrapMode::Clamp, UvTransform::IDENTITY);
        assert!(close(b.eval(Vec2::ZERO), t(0, 0)));
        assert!(close(b.eval(Vec2::ONE), t(2, 1)));
        // Non-finite uvs give zero, not NaN or a panic.
        assert_eq!(b.eval(Vec2::new(f32::NAN, 0.5)), Rgb::ZERO);
        assert_eq!(rep.eval(Vec2::new(f32::INFINITY, 0.5)), Rgb::ZERO);
    }

    #[test]
    fn eval_1_is_luminance_and_mean_is_texel_average() {
        let tex = BitmapTexture::new(image(), FilterType::Bilinear, WrapMode::Repeat, UvTransform::IDENTITY);
        let uv = Vec2::new(0.3, 0.7);
        let c = tex.eval(uv);
        let lum = 0.212671 * c.x + 0.715160 * c.y + 0.072169 * c.z;
        assert!((tex.eval_1(uv) - lum).abs() < 1e-5);
        // Mean over the six texels: x+10y → (0+1+2+10+11+12)/6 = 6; 2x → 2; y → 0.5.
        assert!(close(tex.mean(), Rgb::new(6.0, 2.0, 0.5)));
        // Grey image: eval_1 is the grey value itself.
        let g = RgbImage {
            width: 2,
            height: 2,
            data: vec![Rgb::splat(0.1), Rgb::splat(0.2), Rgb::splat(0.3), Rgb::splat(0.4)],
            grey: true,
        };
        let g = BitmapTexture::new(g, FilterType::Nearest, WrapMode::Repeat, UvTransform::IDENTITY);
        assert_eq!(g.eval_1(Vec2::new(0.75, 0.75)), 0.4);
        assert_eq!(g.eval(Vec2::new(0.75, 0.25)), Rgb::splat(0.2));
    }

    #[test]
    fn to_uv_transform_applies_before_lookup() {
        // Scale u by 3 and shift v by half a texture: uv (0.5/3 · ..) mapping.
        let m = Mat4::from_translation(crate::math::Vec3::new(0.0, 0.5, 0.0))
            * Mat4::from_scale(crate::math::Vec3::new(3.0, 1.0, 1.0));
        let tex = BitmapTexture::new(image(), FilterType::Nearest, WrapMode::Repeat, UvTransform::from_mat4(&m));
        // uv (0.4, 0.2) → (1.2, 0.7): column floor(3.6)=3 → 0 (repeat), row floor(1.4) = 1.
        assert_eq!(tex.eval(Vec2::new(0.4, 0.2)), t(0, 1));
    }

    #[test]
    fn tiny_images_are_padded() {
        let one = RgbImage { width: 1, height: 1, data: vec![Rgb::new(0.3, 0.2, 0.1)], grey: false };
        let tex = BitmapTexture::new(one, FilterType::Bilinear, WrapMode::Repeat, UvTransform::IDENTITY);
        assert_eq!(tex.resolution(), (2, 2));
        assert!(close(tex.eval(Vec2::new(0.1, 0.9)), Rgb::new(0.3, 0.2, 0.1)));
    }

    #[test]
    fn from_props_loads_relative_to_the_xml_and_decodes_srgb() {
        let dir = scratch_dir("bitmap-props");
        std::fs::create_dir_all(dir.join("tex")).unwrap();
        // 2×2 8-bit: top row (128, 0), bottom row (255, 10) in every channel.
        image::GrayImage::from_raw(2, 2, vec![128, 0, 255, 10]).unwrap().save(dir.join("tex/g.png")).unwrap();
        let mut props = Properties::new("bitmap", Location::new(dir.join("scene.xml"), Some(4)));
        props.set("filename", Value::String("tex/g.png".into()), Some(5)).unwrap();
        props.set("filter_type", Value::String("nearest".into()), Some(6)).unwrap();
        let tex = Texture::from_props(&props).unwrap();
        props.check_unused().unwrap();
        assert!(!tex.is_constant());
        assert!((tex.eval(Vec2::new(0.25, 0.25)).x - 0.215_860_5).abs() < 1e-5);
        assert_eq!(tex.eval(Vec2::new(0.75, 0.25)), Rgb::ZERO);
        assert_eq!(tex.eval(Vec2::new(0.25, 0.75)), Rgb::ONE);
        assert!((tex.eval_1(Vec2::new(0.75, 0.75)) - 0.003_035_27).abs() < 1e-6);
        // raw: no decoding.
        props.set("raw", Value::Bool(true), Some(7)).unwrap();
        let raw = Texture::from_props(&props).unwrap();
        assert!((raw.eval(Vec2::new(0.25, 0.25)).x - 128.0 / 255.0).abs() < 1e-6);

        // Errors: missing file (names the image and the XML), bad options.
        let mut bad = Properties::new("bitmap", Location::new(dir.join("scene.xml"), Some(9)));
        bad.set("filename", Value::String("missing.exr".into()), Some(10)).unwrap();
        let e = Texture::from_props(&bad).unwrap_err().to_string();
        assert!(e.contains("missing.exr") && e.contains("scene.xml"), "{e}");
        let mut bad = Properties::new("bitmap", Location::new(dir.join("scene.xml"), Some(9)));
        bad.set("filename", Value::String("tex/g.png".into()), Some(10)).unwrap();
        bad.set("wrap_mode", Value::String("wobble".into()), Some(11)).unwrap();
        assert!(Texture::from_props(&bad).unwrap_err().to_string().contains("wobble"));
        let none = Properties::new("bitmap", Location::new(dir.join("scene.xml"), Some(9)));
        assert!(Texture::from_props(&none).is_err());
    }
}
