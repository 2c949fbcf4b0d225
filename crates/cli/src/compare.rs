//! `pathguide compare TEST.exr REFERENCE.exr [--json]`.

use std::path::PathBuf;

use clap::Args;
use render::film::Image;
use render::metrics;

/// Arguments of `compare`.
#[derive(Args)]
pub struct CompareArgs {
    /// The image to judge (OpenEXR).
    test: PathBuf,
    /// The reference (OpenEXR).
    reference: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(a: CompareArgs) -> render::Result<()> {
    let test = Image::read_exr(&a.test)?;
    let reference = Image::read_exr(&a.reference)?;
    let c = metrics::compare(&test, &reference).map_err(|e| e.with_file(&a.test))?;
    if a.json {
        let v = serde_json::json!({
            "test": a.test.display().to_string(),
            "reference": a.reference.display().to_string(),
            "relmse": c.relmse,
            "relmse_trimmed": c.relmse_trimmed,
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
        println!("relMSE          {:.6e}   (mean of (I-R)^2/(R^2+0.01) over pixels and channels)", c.relmse);
        println!("relMSE trimmed  {:.6e}   (largest 0.1% of per-value errors dropped)", c.relmse_trimmed);
        println!("MSE             {:.6e}", c.mse);
        println!("MAPE            {:.6e}   (mean of |I-R|/(|R|+0.01))", c.mape);
        println!(
            "mean ratio      {:.5} {:.5} {:.5}   (mean(test)/mean(reference) per channel)",
            c.mean_ratio[0], c.mean_ratio[1], c.mean_ratio[2]
        );
        if c.nonfinite_values > 0 {
            println!("non-finite      {} values in the test image", c.nonfinite_values);
        }
    }
    Ok(())
}
