//! Fresnel equations, reflection and refraction in the local frame (Mitsuba's `fresnel.h`).

use crate::math::{safe_sqrt, Vec3};
use crate::spectrum::Rgb;

/// Unpolarised Fresnel reflectance of a dielectric interface.
///
/// `cos_theta_i` is the cosine between the normal and the incident direction (negative when the
/// direction is on the inside); `eta` is the relative IOR interior/exterior. Returns
/// `(F, cos_theta_t, eta_it, eta_ti)`: the reflectance, the signed cosine of the transmitted
/// direction (0 under total internal reflection), the relative IOR along the direction of travel
/// and its reciprocal (the scale of the refracted direction's tangent components).
#[inline]
pub fn fresnel_dielectric(cos_theta_i: f32, eta: f32) -> (f32, f32, f32, f32) {
    let outside = cos_theta_i >= 0.0;
    let rcp_eta = 1.0 / eta;
    let (eta_it, eta_ti) = if outside { (eta, rcp_eta) } else { (rcp_eta, eta) };

    // Snell's law: squared cosine of the transmitted direction.
    let cos_theta_t_sqr = 1.0 - (1.0 - cos_theta_i * cos_theta_i) * (eta_ti * eta_ti);
    let cos_i = cos_theta_i.abs();
    let cos_t = safe_sqrt(cos_theta_t_sqr);

    let index_matched = eta == 1.0;
    let r = if index_matched {
        0.0
    } else if cos_i == 0.0 {
        1.0
    } else {
        let a_s = (cos_i - eta_it * cos_t) / (cos_i + eta_it * cos_t);
        let a_p = (cos_t - eta_it * cos_i) / (cos_t + eta_it * cos_i);
        0.5 * (a_s * a_s + a_p * a_p)
    };

    // The transmitted direction is on the other side of the interface.
    let cos_theta_t = if cos_theta_i >= 0.0 { -cos_t } else { cos_t };
    (r, cos_theta_t, eta_it, eta_ti)
}

/// Unpolarised Fresnel reflectance of a conductor with complex relative IOR `eta + i·k`, per
/// channel, for light arriving from outside (`cos_theta_i` ≥ 0).
#[inline]
pub fn fresnel_conductor(cos_theta_i: f32, eta: Rgb, k: Rgb) -> Rgb {
    let c2 = cos_theta_i * cos_theta_i;
    let s2 = 1.0 - c2;
    let s4 = s2 * s2;

    let temp_1 = eta * eta - k * k - Vec3::splat(s2);
    let a2_pb2 = sqrt_pos(temp_1 * temp_1 + 4.0 * k * k * eta * eta);
    let a = sqrt_pos(0.5 * (a2_pb2 + temp_1));

    let term_1 = a2_pb2 + Vec3::splat(c2);
    let term_2 = 2.0 * cos_theta_i * a;
    let r_s = (term_1 - term_2) / (term_1 + term_2);

    let term_3 = a2_pb2 * c2 + Vec3::splat(s4);
    let term_4 = term_2 * s2;
    let r_p = r_s * (term_3 - term_4) / (term_3 + term_4);

    0.5 * (r_s + r_p)
}

#[inline]
fn sqrt_pos(v: Vec3) -> Vec3 {
    Vec3::new(safe_sqrt(v.x), safe_sqrt(v.y), safe_sqrt(v.z))
}

/// Mitsuba's fitted diffuse Fresnel reflectance ("Fdr") of a dielectric boundary with relative
/// IOR `eta`: the fraction of uniformly diffuse illumination reflected.
pub fn fresnel_diffuse_reflectance(eta: f32) -> f32 {
    if eta < 1.0 {
        // Egan & Hilgeman (1973).
        let inv_eta = 1.0 / eta;
        0.0636 * inv_eta + eta * (eta * -1.4399 + 0.7099) + 0.6681
    } else {
        // d'Eon & Irving (2011), a quintic in 1/eta.
        let x = 1.0 / eta;
        let c = [0.919317f32, -3.4793, 6.75335, -7.80989, 4.98554, -1.36881];
        let mut r = 0.0f32;
        for &ci in c.iter().rev() {
            r = r * x + ci;
        }
        r
    }
}

/// Refraction in the local frame given the `cos_theta_t` and `eta_ti` returned by
/// [`fresnel_dielectric`].
#[inline]
pub fn refract_local(wi: Vec3, cos_theta_t: f32, eta_ti: f32) -> Vec3 {
    Vec3::new(-eta_ti * wi.x, -eta_ti * wi.y, cos_theta_t)
}

/// Refraction of `wi` about the microfacet normal `m` given the `cos_theta_t` and `eta_ti`
/// returned by [`fresnel_dielectric`] for `dot(wi, m)`.
#[inline]
pub fn refract(wi: Vec3, m: Vec3, cos_theta_t: f32, eta_ti: f32) -> Vec3 {
    m * (wi.dot(m) * eta_ti + cos_theta_t) - wi * eta_ti
}

/// Normal-incidence reflectance of a conductor, per channel (for tests and diagnostics).
pub fn conductor_normal_reflectance(eta: Rgb, k: Rgb) -> Rgb {
    let one = Vec3::ONE;
    let num = (eta - one) * (eta - one) + k * k;
    let den = (eta + one) * (eta + one) + k * k;
    num / den
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent reference: the textbook s/p amplitudes in f64.
    fn fresnel_ref(cos_i: f64, eta: f64) -> f64 {
        let (cos_i, eta) = if cos_i < 0.0 { (-cos_i, 1.0 / eta) } else { (cos_i, eta) };
        let sin_t2 = (1.0 - cos_i * cos_i) / (eta * eta);
        if sin_t2 >= 1.0 {
            return 1.0;
        }
        let cos_t = (1.0 - sin_t2).sqrt();
        let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
        let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
        0.5 * (rs * rs + rp * rp)
    }

    #[test]
    fn dielectric_fresnel_matches_textbook_and_snell() {
        for &eta in &[1.5f32, 1.333, 0.7, 2.4] {
            for i in 0..50 {
                let c = -1.0 + 2.0 * (i as f32 + 0.5) / 50.0;
                let (f, ct, eta_it, eta_ti) = fresnel_dielectric(c, eta);
                let r = fresnel_ref(c as f64, eta as f64);
                assert!((f as f64 - r).abs() < 1e-5, "eta {eta} cos {c}: {f} vs {r}");
                assert!((eta_it * eta_ti - 1.0).abs() < 1e-6);
                if f < 1.0 {
                    // Snell: sin_t = sin_i / eta_it, and the transmitted side is the other one.
                    let si = (1.0 - c * c).sqrt();
                    let st = (1.0 - ct * ct).max(0.0).sqrt();
                    assert!((st - si / eta_it).abs() < 1e-4);
                    assert!(ct * c <= 0.0);
                }
            }
        }
        // Normal incidence: ((eta-1)/(eta+1))².
        let (f, ..) = fresnel_dielectric(1.0, 1.5);
        assert!((f - 0.04).abs() < 1e-6);
        // Index matched: no reflection.
        assert_eq!(fresnel_dielectric(0.3, 1.0).0, 0.0);
    }

    #[test]
    fn conductor_fresnel_limits() {
        // k = 0 reduces to the dielectric formula.
        for i in 0..20 {
            let c = (i as f32 + 0.5) / 20.0;
            let f = fresnel_conductor(c, Rgb::splat(1.5), Rgb::ZERO);
            let r = fresnel_ref(c as f64, 1.5) as f32;
            assert!((f - Rgb::splat(r)).abs().max_element() < 1e-4, "{c}: {f} vs {r}");
        }
        // eta = 0, k = 1 is a perfect mirror (Mitsuba's 'none').
        for i in 0..=20 {
            let c = i as f32 / 20.0;
            let f = fresnel_conductor(c, Rgb::ZERO, Rgb::ONE);
            assert!((f - Rgb::ONE).abs().max_element() < 1e-6, "{c}: {f}");
        }
        // Normal incidence matches the closed form.
        let (eta, k) = (Rgb::new(0.2, 0.9, 1.1), Rgb::new(3.9, 2.4, 2.1));
        let f = fresnel_conductor(1.0, eta, k);
        assert!((f - conductor_normal_reflectance(eta, k)).abs().max_element() < 1e-5);
    }

    #[test]
    fn diffuse_fresnel_is_close_to_the_integral() {
        // Fdr = 2 ∫ F(μ) μ dμ, integrated independently with the midpoint rule.
        for &eta in &[1.2f64, 1.5, 2.0, 0.8, 1.0 / 1.5] {
            let n = 20000;
            let mut s = 0.0;
            for i in 0..n {
                let mu = (i as f64 + 0.5) / n as f64;
                s += fresnel_ref(mu, eta) * mu;
            }
            let exact = 2.0 * s / n as f64;
            let fit = fresnel_diffuse_reflectance(eta as f32) as f64;
            assert!((fit - exact).abs() < 0.01 * exact.max(0.05), "eta {eta}: fit {fit}, exact {exact}");
        }
    }
}
