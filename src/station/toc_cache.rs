//! crazyflie-lib's TOC cache kept on disk: one JSON file per TOC, named by the cache key
//! (version byte and CRC, in hex). A warm cache skips fetching every TOC item at connect.

use std::path::{Path, PathBuf};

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
}
