//! Helpers shared by the render crate's integration tests.

use render::integrator::RenderOutput;

/// Per channel: the image mean and its standard error, from the render's per-pixel variance
/// image (pixels are independent estimates).
pub fn mean_se(out: &RenderOutput) -> [(f64, f64); 3] {
    let n = out.image.data.len() as f64;
    let m = out.image.mean();
    std::array::from_fn(|c| {
        let var: f64 = out.variance.data.iter().map(|v| v[c] as f64).sum::<f64>() / (n * n);
        (m[c], var.sqrt())
    })
}
