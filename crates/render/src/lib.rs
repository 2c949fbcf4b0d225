//! The pathguide renderer.
//!
//! Data flows one way: `scene` (Mitsuba 3 XML) builds `geometry` (Embree), `bsdf`, `texture` and
//! `emitter` objects; an `integrator` traces paths through them and writes a `film`.

pub mod bsdf;
pub mod camera;
pub mod emitter;
pub mod error;
pub mod film;
pub mod geometry;
pub mod inspect;
pub mod integrator;
pub mod math;
pub mod metrics;
pub mod sampler;
pub mod scene;
pub mod spectrum;
pub mod texture;
pub mod warp;

pub use error::{Error, Result};
