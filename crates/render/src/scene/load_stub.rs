//! TEMPORARY: stands in for the XML loader until it lands.

use std::path::Path;

use super::Scene;
use crate::error::{Error, Result};

impl Scene {
    /// Load a Mitsuba 3 scene (stub).
    pub fn load(path: &Path, _defines: &[(String, String)]) -> Result<Scene> {
        Err(Error::in_file(path, "scene loading is not implemented yet"))
    }
}
