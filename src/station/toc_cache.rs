//! crazyflie-lib's TOC caches: on disk, one JSON file per TOC, named by the cache key
//! (version byte and CRC, in hex); and a flight's [`TocStore`], in memory for the run and
//! backed by the disk cache. A warm cache skips fetching every TOC item at connect.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crazyflie_lib::TocCache;

/// A TOC cache in a folder (created on first store).
#[derive(Debug, Clone)]
pub struct DiskTocCache {
    dir: PathBuf,
}

impl DiskTocCache {
    /// A cache in `dir`.
    pub fn new(dir: impl AsRef<Path>) -> Self {
        DiskTocCache {
            dir: dir.as_ref().to_path_buf(),
        }
    }

    fn file(&self, key: &[u8]) -> PathBuf {
        let name: String = key.iter().map(|b| format!("{b:02x}")).collect();
        self.dir.join(format!("{name}.json"))
    }
}

impl TocCache for DiskTocCache {
    fn get_toc(&self, key: &[u8]) -> Option<String> {
        std::fs::read_to_string(self.file(key)).ok()
    }

    fn store_toc(&self, key: &[u8], toc: &str) {
        // A cache that cannot be written only costs the next connect its speed.
        if std::fs::create_dir_all(&self.dir).is_ok() {
            let tmp = self.file(key).with_extension("tmp");
            if std::fs::write(&tmp, toc).is_ok() {
                let _ = std::fs::rename(&tmp, self.file(key));
            }
        }
    }
}

/// The TOCs a run knows: in memory (shared by every drone: drones of one firmware have the
/// same TOCs, and a lost link connected again fetches none), and on disk when there is a
/// cache folder. Cloning shares it.
#[derive(Debug, Clone, Default)]
pub struct TocStore {
    memory: Arc<Mutex<HashMap<Vec<u8>, String>>>,
    disk: Option<DiskTocCache>,
}

impl TocStore {
    /// A store backed by the disk cache in `dir`, if any.
    pub fn new(dir: Option<&Path>) -> Self {
        TocStore {
            memory: Arc::default(),
            disk: dir.map(DiskTocCache::new),
        }
    }

    /// Whether the run knows no TOC yet (its first connect fetches them, or reads the disk).
    pub fn is_empty(&self) -> bool {
        self.memory().is_empty()
    }

    fn memory(&self) -> std::sync::MutexGuard<'_, HashMap<Vec<u8>, String>> {
        self.memory.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl TocCache for TocStore {
    fn get_toc(&self, key: &[u8]) -> Option<String> {
        if let Some(t) = self.memory().get(key) {
            return Some(t.clone());
        }
        let t = self.disk.as_ref()?.get_toc(key)?;
        self.memory().insert(key.to_vec(), t.clone());
        Some(t)
    }

    fn store_toc(&self, key: &[u8], toc: &str) {
        self.memory().insert(key.to_vec(), toc.to_string());
        if let Some(d) = &self.disk {
            d.store_toc(key, toc);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stores_and_reads_back() {
        let dir = std::env::temp_dir().join(format!("cfbridge-toc-{}", std::process::id()));
        let c = DiskTocCache::new(&dir);
        assert_eq!(c.get_toc(&[1, 2, 3]), None);
        c.store_toc(&[1, 2, 3], "{\"a\":1}");
        assert_eq!(c.get_toc(&[1, 2, 3]).as_deref(), Some("{\"a\":1}"));
        assert!(dir.join("010203.json").exists());
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_store_keeps_what_it_learns_and_reads_the_disk_through() {
        let dir = std::env::temp_dir().join(format!("cfbridge-tocs-{}", std::process::id()));
        DiskTocCache::new(&dir).store_toc(&[9], "disk");
        let s = TocStore::new(Some(&dir));
        assert_eq!(s.get_toc(&[9]).as_deref(), Some("disk"));
        s.store_toc(&[1], "new");
        let shared = s.clone();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(shared.get_toc(&[1]).as_deref(), Some("new"), "from memory");
        assert_eq!(shared.get_toc(&[9]).as_deref(), Some("disk"), "remembered");
        let bare = TocStore::new(None);
        bare.store_toc(&[2], "mem");
        assert_eq!(bare.get_toc(&[2]).as_deref(), Some("mem"));
        assert_eq!(bare.get_toc(&[3]), None);
    }
}
