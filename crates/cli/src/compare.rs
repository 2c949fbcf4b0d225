//! `pathguide compare TEST.exr REFERENCE.exr [--halves A.exr B.exr] [--json]`.
//!
//! With the reference's two independent halves (given, or `<REFERENCE stem>-a.exr` and
//! `-b.exr` beside the reference) it also prints the noise-corrected relMSE, the reference's own
//! noise removed (see `render::metrics::RelMse`).

use std::path::{Path, PathBuf};

use clap::Args;
use render::film::Image;
use render::metrics::{self, ReferenceNoise};
use render::Error;

/// Arguments of `compare`.
#[derive(Args)]
pub struct CompareArgs {
    /// The image to judge (OpenEXR).
    test: PathBuf,
    /// The reference (OpenEXR).
    reference: PathBuf,
    /// The reference's two independent halves (each with half its samples), for the
    /// noise-corrected relMSE. Default: `<REFERENCE stem>-a.exr` and `-b.exr` beside the
    /// reference, when both exist.
    #[arg(long, num_args = 2, value_names = ["A.exr", "B.exr"])]
    halves: Option<Vec<PathBuf>>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// `<stem>-a.exr` and `<stem>-b.exr` beside `reference`.
pub fn halves_paths(reference: &Path) -> (PathBuf, PathBuf) {
    let stem = reference.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let dir = reference.parent().unwrap_or(Path::new(""));
    (dir.join(format!("{stem}-a.exr")), dir.join(format!("{stem}-b.exr")))
}

/// The halves beside `reference` if both exist. When only one does, a warning goes to stderr
/// and there are none.
pub fn halves_beside(reference: &Path) -> Option<(PathBuf, PathBuf)> {
    let (a, b) = halves_paths(reference);
    match (a.is_file(), b.is_file()) {
        (true, true) => Some((a, b)),
        (false, false) => None,
        (has_a, _) => {
            let (found, missing) = if has_a { (&a, &b) } else { (&b, &a) };
            eprintln!(
                "pathguide: warning: {} exists but {} does not: no noise correction for {}",
                found.display(),
                missing.display(),
                reference.display()
            );
            None
        }
    }
}

/// Read the halves `a` and `b` of `reference` (read from `reference_path`). Errors are one line
/// naming the file: unreadable, or not the reference's size.
pub fn read_halves(a: &Path, b: &Path, reference: &Image, reference_path: &Path) -> render::Result<(Image, Image)> {
    let read = |p: &Path| -> render::Result<Image> {
        let img = Image::read_exr(p).map_err(|e| e.with_file(p))?;
        if (img.width, img.height) != (reference.width, reference.height) {
            return Err(Error::in_file(
                p,
                format!(
                    "reference half is {}x{} but the reference {} is {}x{}",
                    img.width,
                    img.height,
                    reference_path.display(),
                    reference.width,
                    reference.height
                ),
            ));
        }
        Ok(img)
    };
    Ok((read(a)?, read(b)?))
}

/// A relMSE value for the text output, with a remark when it is not positive.
fn corrected_text(v: f64) -> String {
    if v > 0.0 {
        format!("{v:.6e}")
    } else {
        format!("{v:.6e}   (≤ 0: the render's error is below the reference's own noise)")
    }
}

pub fn run(a: CompareArgs) -> render::Result<()> {
    let test = Image::read_exr(&a.test)?;
    let reference = Image::read_exr(&a.reference)?;
    if (test.width, test.height) != (reference.width, reference.height) {
        return Err(Error::in_file(
            &a.test,
            format!(
                "image sizes differ: {}x{} vs reference {}x{}",
                test.width, test.height, reference.width, reference.height
            ),
        ));
    }
    let (halves, explicit) = match &a.halves {
        Some(h) => (Some((h[0].clone(), h[1].clone())), true),
        None => (halves_beside(&a.reference), false),
    };
    let noise = match &halves {
        Some((ha, hb)) => {
            let (ia, ib) = read_halves(ha, hb, &reference, &a.reference)?;
            Some(ReferenceNoise::from_halves(&ia, &ib).map_err(|e| e.with_file(hb))?)
        }
        None => None,
    };
    let c = metrics::compare_with_noise(&test, &reference, noise.as_ref()).map_err(|e| e.with_file(&a.test))?;
    if a.json {
        let v = serde_json::json!({
            "test": a.test.display().to_string(),
            "reference": a.reference.display().to_string(),
            "relmse": c.relmse,
            "relmse_trimmed": c.relmse_trimmed,
            "relmse_corrected": c.relmse_corrected,
            "relmse_trimmed_corrected": c.relmse_trimmed_corrected,
            "reference_halves": halves.as_ref().map(|(x, y)| [x.display().to_string(), y.display().to_string()]),
            "relmse_definition": metrics::COMPARE_DEFINITION,
            "mse": c.mse,
            "mape": c.mape,
            "mean_ratio": c.mean_ratio,
            "mean_test": c.mean_test,
            "mean_reference": c.mean_reference,
            "nonfinite_values": c.nonfinite_values,
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        println!("relMSE                    {:.6e}   (mean of (I-R)^2/(R^2+0.01) over pixels and channels)", c.relmse);
        println!("relMSE trimmed            {:.6e}   (largest 0.1% of per-value errors dropped)", c.relmse_trimmed);
        match (&halves, c.relmse_corrected, c.relmse_trimmed_corrected) {
            (Some((ha, hb)), Some(rc), Some(tc)) => {
                println!(
                    "relMSE corrected          {}   (mean of ((I-R)^2-(A-B)^2/4)/(R^2+0.01): the reference's own noise removed)",
                    corrected_text(rc)
                );
                println!(
                    "relMSE trimmed corrected  {}   (the same over the values relMSE trimmed keeps)",
                    corrected_text(tc)
                );
                println!(
                    "reference halves          A {}, B {} ({})",
                    ha.display(),
                    hb.display(),
                    if explicit { "given with --halves" } else { "found beside the reference" }
                );
            }
            _ => {
                let (pa, pb) = halves_paths(&a.reference);
                println!(
                    "reference halves          none ({} and {} not found; --halves A.exr B.exr gives them): no noise correction",
                    pa.display(),
                    pb.display()
                );
            }
        }
        println!("MSE                       {:.6e}", c.mse);
        println!("MAPE                      {:.6e}   (mean of |I-R|/(|R|+0.01))", c.mape);
        println!(
            "mean ratio                {:.5} {:.5} {:.5}   (mean(test)/mean(reference) per channel)",
            c.mean_ratio[0], c.mean_ratio[1], c.mean_ratio[2]
        );
        if c.nonfinite_values > 0 {
            println!("non-finite                {} values in the test image", c.nonfinite_values);
        }
    }
    Ok(())
}
