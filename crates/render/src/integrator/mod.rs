//! Integrators: `path` (and the guided ones of later issues), sharing one path-vertex loop.
