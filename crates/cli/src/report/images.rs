//! The report's images: tone-mapped PNGs (one exposure per scene) and false-colour per-pixel
//! relMSE maps (one log10 range per scene).

use std::path::Path;

use rayon::prelude::*;
use render::film::Image;
use render::metrics;
use render::spectrum::{luminance, srgb_to_linear, Rgb};

use super::colormap::{viridis, NONFINITE};
use super::SceneResult;

/// Percentiles of the per-pixel relMSE (over all runs of a scene) that bound its map's range.
pub const MAP_RANGE_PERCENTILES: (f64, f64) = (0.01, 0.999);

/// What the page needs to know about the images written for one scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneImages {
    /// Image width in pixels (from the EXRs).
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Exposure (EV, a factor 2^EV) applied to every PNG of the scene.
    pub exposure_ev: f64,
    /// The reference's PNG relative to DIR.
    pub reference_png: Option<String>,
    /// Per run (in order): its PNG and, with a reference, its relMSE map, relative to DIR.
    pub runs: Vec<RunImages>,
    /// log10 of the per-pixel relMSE at the map's low and high ends, with a reference.
    pub map_range: Option<[f64; 2]>,
    /// Pixels that were not finite in some run (painted magenta in the maps).
    pub nonfinite_pixels: u64,
}

/// The images of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunImages {
    /// Tone-mapped PNG.
    pub png: String,
    /// False-colour relMSE map.
    pub relmse_png: Option<String>,
}

/// `rel` (an EXR path relative to DIR, `/`-separated) with its `.exr` extension replaced by
/// `suffix`: `cbox/ppg.exr` → `cbox/ppg-relmse.png`.
pub fn sibling(rel: &str, suffix: &str) -> String {
    let stem =
        if rel.len() >= 4 && rel[rel.len() - 4..].eq_ignore_ascii_case(".exr") { &rel[..rel.len() - 4] } else { rel };
    format!("{stem}{suffix}")
}

/// `values` in ascending order.
fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_unstable_by(|a, b| a.total_cmp(b));
    v
}

/// The `q`-quantile (q in [0, 1]) of `v`, sorted ascending, interpolating linearly between
/// order statistics (NumPy's default). Non-finite values must be removed first. `None` for no
/// values.
fn percentile_of_sorted(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let i = x.floor() as usize;
    let j = (i + 1).min(v.len() - 1);
    Some(v[i] + (v[j] - v[i]) * (x - i as f64))
}

/// The log10 range of a scene's maps from its per-pixel errors (non-finite entries ignored):
/// from the 1st to the 99.9th percentile, at least 0.1 decades wide, at most 12.
pub fn map_range(errors: &[f64]) -> [f64; 2] {
    let finite: Vec<f64> = errors.iter().copied().filter(|e| e.is_finite()).collect();
    let finite = sorted(&finite);
    let lo = percentile_of_sorted(&finite, MAP_RANGE_PERCENTILES.0).unwrap_or(0.0);
    let hi = percentile_of_sorted(&finite, MAP_RANGE_PERCENTILES.1).unwrap_or(0.0);
    let hi_l = if hi > 0.0 { hi.log10() } else { -6.0 };
    let lo_l = if lo > 0.0 { lo.log10() } else { hi_l - 3.0 };
    let lo_l = lo_l.max(hi_l - 12.0);
    if hi_l - lo_l < 0.1 {
        [hi_l - 0.1, hi_l]
    } else {
        [lo_l, hi_l]
    }
}

/// Per-pixel relMSE, the mean over channels of (I−R)²/(R²+0.01); NaN where a pixel of `test`
/// or `reference` is not finite.
pub fn pixel_relmse(test: &Image, reference: &Image) -> render::Result<Vec<f64>> {
    let per_value = metrics::relative_squared_errors(test, reference)?;
    Ok(per_value
        .chunks_exact(3)
        .zip(test.data.iter().zip(&reference.data))
        .map(|(e, (t, r))| {
            if render::spectrum::is_finite(*t) && render::spectrum::is_finite(*r) {
                (e[0] + e[1] + e[2]) / 3.0
            } else {
                f64::NAN
            }
        })
        .collect())
}

/// The exposure for a scene's PNGs, from its reference (or first image), in half stops: 0 EV,
/// as the scene is meant to be seen, unless the image is badly exposed. Overexposed (median
/// luminance above 1, most of the image would clip): bring the median to 0.18. Underexposed
/// (99th percentile of luminance below 1/8): bring that percentile to 1. Bright light sources
/// in view do not count as overexposure.
pub fn scene_exposure(img: &Image) -> f64 {
    let lum: Vec<f64> = img.data.iter().map(|p| luminance(*p) as f64).filter(|l| l.is_finite() && *l >= 0.0).collect();
    let lum = sorted(&lum);
    let half_stops = |ev: f64| (ev * 2.0).round() / 2.0;
    match (percentile_of_sorted(&lum, 0.5), percentile_of_sorted(&lum, 0.99)) {
        (Some(median), _) if median > 1.0 => half_stops((0.18 / median).log2()),
        (_, Some(p)) if p > 0.0 && p < 0.125 => half_stops(-p.log2()),
        _ => 0.0,
    }
}

/// `img` scaled by 2^ev (the PNG writer then clamps and sRGB-encodes).
fn exposed(img: &Image, ev: f64) -> Image {
    let k = 2f64.powf(ev) as f32;
    Image { width: img.width, height: img.height, data: img.data.iter().map(|p| *p * k).collect() }
}

/// The false-colour map of per-pixel errors over the log10 range `range`.
pub fn error_map(errors: &[f64], width: u32, height: u32, range: [f64; 2]) -> Image {
    let data = errors
        .iter()
        .map(|&e| {
            let c = if e.is_finite() {
                let t = if e > 0.0 { (e.log10() - range[0]) / (range[1] - range[0]) } else { 0.0 };
                viridis(t)
            } else {
                NONFINITE
            };
            // write_png sRGB-encodes linear values: hand it the linear value of each 8-bit code.
            Rgb::new(
                srgb_to_linear(c[0] as f32 / 255.0),
                srgb_to_linear(c[1] as f32 / 255.0),
                srgb_to_linear(c[2] as f32 / 255.0),
            )
        })
        .collect();
    Image { width, height, data }
}

/// Read an EXR relative to `dir`, checking its size against the scene's.
fn read(dir: &Path, rel: &str, scene: &SceneResult) -> Result<Image, String> {
    let path = dir.join(rel);
    let img = Image::read_exr(&path).map_err(|e| e.with_file(&path).to_string())?;
    if img.width != scene.width || img.height != scene.height {
        return Err(format!(
            "{}: image is {}x{}, but results.json gives scene {} as {}x{}",
            path.display(),
            img.width,
            img.height,
            scene.name,
            scene.width,
            scene.height
        ));
    }
    Ok(img)
}

fn write_png(dir: &Path, rel: &str, img: &Image) -> Result<(), String> {
    let path = dir.join(rel);
    img.write_png(&path).map_err(|e| e.with_file(&path).to_string())
}

/// Write a scene's PNGs and relMSE maps into `dir`.
pub fn write_scene_images(dir: &Path, scene: &SceneResult) -> Result<SceneImages, String> {
    let reference = match &scene.reference {
        Some(rel) => Some(read(dir, rel, scene)?),
        None => None,
    };
    let runs: Vec<Image> =
        scene.runs.par_iter().map(|r| read(dir, &r.exr, scene)).collect::<Result<Vec<_>, String>>()?;
    let exposure_ev = reference.as_ref().or(runs.first()).map(scene_exposure).unwrap_or(0.0);

    let reference_png = match (&scene.reference, &reference) {
        (Some(rel), Some(img)) => {
            let png = sibling(rel, ".png");
            write_png(dir, &png, &exposed(img, exposure_ev))?;
            Some(png)
        }
        _ => None,
    };
    let pngs: Vec<String> = scene
        .runs
        .par_iter()
        .zip(&runs)
        .map(|(r, img)| {
            let png = sibling(&r.exr, ".png");
            write_png(dir, &png, &exposed(img, exposure_ev)).map(|()| png)
        })
        .collect::<Result<_, String>>()?;

    let (mut map_pngs, mut map_range_out, mut nonfinite) = (vec![None; runs.len()], None, 0u64);
    if let Some(reference) = &reference {
        let errors: Vec<Vec<f64>> = scene
            .runs
            .par_iter()
            .zip(&runs)
            .map(|(r, img)| pixel_relmse(img, reference).map_err(|e| e.with_file(&dir.join(&r.exr)).to_string()))
            .collect::<Result<_, String>>()?;
        let all: Vec<f64> = errors.iter().flatten().copied().collect();
        nonfinite = all.iter().filter(|e| !e.is_finite()).count() as u64;
        let range = map_range(&all);
        map_pngs = scene
            .runs
            .par_iter()
            .zip(&errors)
            .map(|(r, e)| {
                let png = sibling(&r.exr, "-relmse.png");
                write_png(dir, &png, &error_map(e, reference.width, reference.height, range)).map(|()| Some(png))
            })
            .collect::<Result<_, String>>()?;
        map_range_out = Some(range);
    }
    let (width, height) = (scene.width, scene.height);
    Ok(SceneImages {
        width,
        height,
        exposure_ev,
        reference_png,
        runs: pngs.into_iter().zip(map_pngs).map(|(png, relmse_png)| RunImages { png, relmse_png }).collect(),
        map_range: map_range_out,
        nonfinite_pixels: nonfinite,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_interpolates_order_statistics() {
        let percentile = |v: &[f64], q: f64| percentile_of_sorted(&sorted(v), q);
        let v = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(percentile(&v, 1.0), Some(5.0));
        assert_eq!(percentile(&v, 0.5), Some(3.0));
        // 0.1 × 4 = 0.4 of the way from 1 to 2.
        assert!((percentile(&v, 0.1).unwrap() - 1.4).abs() < 1e-12);
        assert_eq!(percentile(&[], 0.5), None);
        assert_eq!(percentile(&[7.0], 0.3), Some(7.0));
    }

    #[test]
    fn map_range_spans_the_1st_to_the_999th_permille() {
        // 10⁻⁶ … 10⁰ in 100 001 log-uniform steps: percentile q sits at 10^(-6 + 6q).
        let n = 100_001;
        let v: Vec<f64> = (0..n).map(|i| 10f64.powf(-6.0 + 6.0 * i as f64 / (n - 1) as f64)).collect();
        let [lo, hi] = map_range(&v);
        assert!((lo - (-6.0 + 6.0 * 0.01)).abs() < 1e-3, "{lo}");
        assert!((hi - (-6.0 + 6.0 * 0.999)).abs() < 1e-3, "{hi}");
        // Non-finite values are ignored, identical errors still give a usable range.
        let [lo, hi] = map_range(&[f64::NAN, 1e-2, 1e-2, f64::INFINITY]);
        assert!((hi - -2.0).abs() < 1e-12 && lo < hi);
        let [lo, hi] = map_range(&[0.0; 10]);
        assert!(lo < hi);
    }

    #[test]
    fn pixel_errors_and_map_colours() {
        let reference = Image { width: 3, height: 1, data: vec![Rgb::splat(1.0); 3] };
        let mut test = reference.clone();
        test.data[1] = Rgb::new(2.0, 1.0, 1.0); // (1)²/(1.01)/3 in the mean over channels
        test.data[2] = Rgb::new(f32::NAN, 1.0, 1.0);
        let e = pixel_relmse(&test, &reference).unwrap();
        assert_eq!(e[0], 0.0);
        assert!((e[1] - 1.0 / 1.01 / 3.0).abs() < 1e-9);
        assert!(e[2].is_nan());
        let map = error_map(&e, 3, 1, [-3.0, -0.5]);
        let code = |p: Rgb| [p.x, p.y, p.z].map(|v| (render::spectrum::linear_to_srgb(v) * 255.0 + 0.5) as u8);
        assert_eq!(code(map.data[0]), viridis(0.0));
        // log10(0.33) ≈ −0.48 lies above the range: the top colour.
        assert_eq!(code(map.data[1]), viridis(1.0));
        assert_eq!(code(map.data[2]), NONFINITE);
    }

    #[test]
    fn exposure_is_zero_for_well_exposed_scenes() {
        let img = |v: f32| Image { width: 2, height: 1, data: vec![Rgb::splat(v); 2] };
        assert_eq!(scene_exposure(&img(0.5)), 0.0);
        assert_eq!(scene_exposure(&img(1.0)), 0.0);
        assert_eq!(scene_exposure(&img(0.0)), 0.0);
        // Underexposed: log2(1/0.01) = 6.64 → 6.5 in half stops.
        assert_eq!(scene_exposure(&img(0.01)), 6.5);
        // Overexposed: log2(0.18/4) = −4.47 → −4.5.
        assert_eq!(scene_exposure(&img(4.0)), -4.5);
        // A visible light (5 % of the pixels at radiance 20) is no reason to darken the scene.
        let mut lit = Image { width: 100, height: 1, data: vec![Rgb::splat(0.3); 100] };
        for p in &mut lit.data[..5] {
            *p = Rgb::splat(20.0);
        }
        assert_eq!(scene_exposure(&lit), 0.0);
    }

    #[test]
    fn siblings_replace_the_extension() {
        assert_eq!(sibling("cbox/ppg.exr", ".png"), "cbox/ppg.png");
        assert_eq!(sibling("cbox/ppg.EXR", "-relmse.png"), "cbox/ppg-relmse.png");
        assert_eq!(sibling("cbox/ppg", ".png"), "cbox/ppg.png");
    }
}
