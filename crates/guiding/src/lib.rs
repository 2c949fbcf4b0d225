//! The path-guiding library of pathguide (Vorba et al. 2014, Herholz et al. 2016).
//!
//! It knows directions, points and weights, never a renderer type. Filled in by issue 3.
