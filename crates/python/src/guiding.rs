//! The learnt distribution (`pathguide.train`, `pathguide.Guiding`): waits for `render::inspect`.

use pyo3::prelude::*;

/// Add the guiding API to the module.
pub(crate) fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
