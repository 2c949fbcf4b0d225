//! Chi-square goodness-of-fit tests for direction samplers.
