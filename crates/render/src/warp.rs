//! Warps from the unit square to common domains, with their densities (Mitsuba's `warp`).
//!
//! INTERFACE CONTRACT — filled in with chi-square tests by the sampling work.

use crate::math::{Vec2, Vec3, INV_PI, PI};

/// Cosine-weighted hemisphere (Malley's method via the concentric disk).
pub fn square_to_cosine_hemisphere(u: Vec2) -> Vec3 {
    let d = square_to_uniform_disk_concentric(u);
    let z = (1.0 - d.length_squared()).max(0.0).sqrt();
    Vec3::new(d.x, d.y, z)
}

/// Density of `square_to_cosine_hemisphere`.
pub fn square_to_cosine_hemisphere_pdf(v: Vec3) -> f32 {
    if v.z > 0.0 {
        v.z * INV_PI
    } else {
        0.0
    }
}

/// Shirley–Chiu concentric map to the unit disk.
pub fn square_to_uniform_disk_concentric(u: Vec2) -> Vec2 {
    let r1 = 2.0 * u.x - 1.0;
    let r2 = 2.0 * u.y - 1.0;
    if r1 == 0.0 && r2 == 0.0 {
        return Vec2::ZERO;
    }
    let (r, phi) =
        if r1 * r1 > r2 * r2 { (r1, (PI / 4.0) * (r2 / r1)) } else { (r2, PI / 2.0 - (r1 / r2) * (PI / 4.0)) };
    Vec2::new(r * phi.cos(), r * phi.sin())
}
