//! The path-guiding library of pathguide (Vorba et al. 2014, Herholz et al. 2016).
//!
//! It knows directions, points and weights, never a renderer type (like Intel Open PGL):
//!
//! * [`chart`]: equal-area charts between the hemisphere (local frame, z = normal) and 2D:
//!   Vorba's [`ConcentricSquare`] and the [`LambertDisk`].
//! * [`gmm`]: the fixed-capacity 2D Gaussian mixture [`Gmm`] (precision form): density,
//!   sampling, density over directions through a chart.
//! * [`em`]: Vorba's weighted stepwise EM with MAP priors ([`EmState`]): a batch fit for a new
//!   distribution and on-line updates that continue the same sufficient statistics.
//! * [`distribution`]: what a guided vertex samples at render time: radiance mixtures
//!   ([`GuideMixture`]) and BSDF lobes ([`LobeMixture`]) with everything precomputed, and their
//!   product as its pair terms ([`ProductTerms`]).
//! * [`product`](mod@product): the closed-form product of two mixtures (log-space weights) and its mass.
//! * [`reduce`](mod@reduce): moment-preserving reduction of a mixture under Runnalls' KL bound.
//! * [`bsdf_table`]: per-material tables of lobe mixtures over the fixed direction and a
//!   roughness parameter ([`BsdfTable`], Herholz et al. 2016), fitted from BSDF closures, with
//!   interpolation between roughness rows, a binary file format and a cache ([`TableStore`]).
//! * [`cache`]: Vorba's spatial cache, the [`GuidingField`]: lazily created records with
//!   validity radii, progressive refresh, lock-free lookups; and the [`FrozenField`] rendering
//!   reads (the lookup structure and one mixture per record, nothing of training).
//! * [`persist`]: saving and loading a trained field (versioned, checksummed binary format).
//! * `binary` (internal): the byte writer, bounds-checked reader and FNV-1a checksum both binary
//!   formats (saved fields, BSDF tables) use.
//! * `simd` (internal): four f32 lanes (SSE2 on x86-64, arrays elsewhere) for the render-time
//!   kernels and the stepwise EM.
//! * [`sdtree`]: the SD-tree of Müller et al. 2017 (Practical Path Guiding): a spatial binary
//!   tree ([`SdTree`]) of directional quadtrees over the sphere ([`DTree`]) with the learnt BSDF
//!   sampling fraction ([`Adam`]).

// Structure-of-arrays code indexes several arrays in lockstep.
#![allow(clippy::needless_range_loop)]

mod binary;
pub mod bsdf_table;
pub mod cache;
pub mod chart;
pub mod distribution;
pub mod em;
pub mod gmm;
pub mod persist;
pub mod product;
pub mod reduce;
pub mod sdtree;
mod simd;

pub use bsdf_table::{
    BinFit, BsdfTable, Lobe, LobeGmm, MixtureLerp, TableConfig, TableError, TableSource, TableStore,
    MAX_LOBE_COMPONENTS,
};
pub use cache::{
    Bounds, FieldConfig, FieldError, Frame, FrozenField, FrozenMixture, FrozenRecord, GuidingField, Particle, Record,
    RecordRef,
};
pub use chart::{Chart, ConcentricSquare, Dir, Domain, LambertDisk, Point};
pub use distribution::{GuideMixture, LobeMixture, ProductTerms, PRODUCT_TERMS};
pub use em::{EmConfig, EmState, FitInfo, Sample};
pub use gmm::{Component, Gmm, Mixture, MAX_COMPONENTS};
pub use persist::PersistError;
pub use product::{product, product_into, prune, Product, ProductGmm, PRODUCT_CAPACITY};
pub use reduce::{reduce, ReduceInfo};
pub use sdtree::{Adam, DTree, DirectionalFilter, FractionLoss, SdRecord, SdTree};
/// The workspace's one SplitMix64 generator and finaliser (the `splitmix` crate), for the
/// renderer's seed mixing and tests.
pub use splitmix::{mix64, SplitMix64};
