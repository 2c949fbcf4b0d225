//! Tests of the guided sampling routine (χ² against the combined density).
