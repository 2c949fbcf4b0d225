//! [`TableStore`]: tables cached by a caller-chosen key, in memory and optionally on disk.

use super::format::put_config;
use super::{BsdfTable, TableConfig, TableError};
use crate::binary::{fnv1a64, Writer};
use crate::chart::Dir;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Tables by (key, encoded configuration).
type TableMap = HashMap<(String, Vec<u8>), Arc<BsdfTable>>;

/// Where [`TableStore::get_or_fit`] found a table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableSource {
    /// Already in the store's memory.
    Memory,
    /// Read from the store's directory.
    Disk,
    /// Fitted now (and written to the directory, if the store has one).
    Fitted,
}

/// A cache of BSDF tables keyed by a material description and the table configuration: in
/// memory, and optionally as files `<hash>.pgbt` in a directory (a file that is missing,
/// corrupt, or for another key or configuration is refitted and rewritten). Two threads asking
/// for the same missing table at once may both fit it; the results are identical.
#[derive(Debug, Default)]
pub struct TableStore {
    dir: Option<PathBuf>,
    tables: Mutex<TableMap>,
}

impl TableStore {
    /// A store that keeps tables in memory only.
    pub fn in_memory() -> Self {
        TableStore::default()
    }

    /// A store that also keeps tables as files in `dir` (created if needed).
    pub fn with_dir(dir: impl Into<PathBuf>) -> Self {
        TableStore { dir: Some(dir.into()), tables: Mutex::default() }
    }

    /// The file that holds the table of `key` and `config` in `dir`.
    pub fn file_for(dir: &Path, key: &str, config: &TableConfig) -> PathBuf {
        let mut w = Writer::default();
        w.bytes(key.as_bytes());
        w.u8(0);
        put_config(&mut w, config);
        dir.join(format!("{:016x}.pgbt", fnv1a64(&w.0)))
    }

    /// The table of the material `key` (any string that determines the closures' lobe, e.g. the
    /// BSDF's type and parameters) under `config`: from memory, else from the directory, else
    /// fitted with the closures (see [`BsdfTable::fit`]) and stored.
    pub fn get_or_fit<S, E>(
        &self,
        key: &str,
        config: &TableConfig,
        sample: S,
        eval: E,
    ) -> Result<(Arc<BsdfTable>, TableSource), TableError>
    where
        S: Fn(f32, Dir, [f32; 3]) -> Option<(Dir, f32)> + Sync,
        E: Fn(f32, Dir, Dir) -> f32 + Sync,
    {
        let mut cfg = Writer::default();
        put_config(&mut cfg, config);
        let id = (key.to_string(), cfg.0);
        if let Some(t) = self.tables.lock().unwrap_or_else(|e| e.into_inner()).get(&id) {
            return Ok((Arc::clone(t), TableSource::Memory));
        }
        let file = self.dir.as_ref().map(|d| Self::file_for(d, key, config));
        let from_disk =
            file.as_ref().and_then(|f| BsdfTable::load(f).ok()).filter(|t| t.key() == key && t.config() == config);
        let (table, source) = match from_disk {
            Some(t) => (t, TableSource::Disk),
            None => {
                let t = BsdfTable::fit(config, sample, eval)?.with_key(key);
                if let (Some(dir), Some(f)) = (&self.dir, &file) {
                    std::fs::create_dir_all(dir)?;
                    t.save(f)?;
                }
                (t, TableSource::Fitted)
            }
        };
        let table = Arc::new(table);
        self.tables.lock().unwrap_or_else(|e| e.into_inner()).insert(id, Arc::clone(&table));
        Ok((table, source))
    }
}
