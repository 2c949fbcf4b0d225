//! The distribution inspector: what a guided integrator learnt at one pixel, next to the truth.
//!
//! At the first non-delta vertex seen through a pixel (delta bounces are followed), the
//! inspector evaluates on two grids of directions in the vertex's frame (z = the shading normal
//! on the camera's side) — the equal-area Lambert disk of the hemisphere and a latitude-longitude
//! map of the sphere — the learnt incident-radiance distribution, the BSDF lobe mixture, their
//! product after reduction, the density the integrator samples, and the ground truth computed by
//! brute force: incident radiance (split into the emission seen directly and the rest) times the
//! BSDF and the cosine, averaged over many path-traced samples per direction pixel. This is what
//! Herholz et al. 2016's figures show to explain where a guide helps or fails.

pub mod field;

pub use field::{CacheRecord, LearntField};
