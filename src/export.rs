//! `cfbridge export --csv`: one CSV file per topic of a recording, one row per message, the
//! JSON flattened into columns (`drones.2.u_f.0`), for pandas and spreadsheets.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::replay::{ReplayError, read};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReplayError),
    /// A CSV file could not be written.
    #[error("{}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                flatten(&key(k), x, out);
            }
        }
        serde_json::Value::Array(a) => {
            for (k, x) in a.iter().enumerate() {
                flatten(&key(&k.to_string()), x, out);
            }
        }
        serde_json::Value::String(s) => out.push((prefix.to_string(), s.clone())),
        serde_json::Value::Null => out.push((prefix.to_string(), String::new())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

/// One topic's table: its columns in first-seen order, and its rows (column -> cell).
type Table = (Vec<String>, Vec<BTreeMap<String, String>>);

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Export {
    /// The CSV files.
    pub files: Vec<PathBuf>,
    /// Messages exported.
    pub messages: usize,
    /// Why the recording ended before its end, if it did (the messages before are exported).
    pub truncated: Option<String>,
}

/// Writes `DIR/<topic>.csv` for every topic of the recording at `path` (`/law/tick` becomes
/// `law_tick.csv`), up to the first damage.
pub fn export_csv(path: &Path, dir: &Path) -> Result<Export, ExportError> {
    let rec = read(path)?;
    let mut tables: BTreeMap<String, Table> = BTreeMap::new();
    for (k, (topic, data)) in rec.messages.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_slice(data).unwrap_or(serde_json::Value::Null);
        let mut cells = Vec::new();
        flatten("", &v, &mut cells);
        let (columns, rows) = tables.entry(topic.clone()).or_default();
        let mut row = BTreeMap::new();
        row.insert("message".to_string(), k.to_string());
        for (c, x) in cells {
            if !columns.contains(&c) {
                columns.push(c.clone());
            }
            row.insert(c, x);
        }
        rows.push(row);
    }
    let write_err = |path: &Path, source| ExportError::Write {
        path: path.to_path_buf(),
        source,
    };
    std::fs::create_dir_all(dir).map_err(|e| write_err(dir, e))?;
    let mut written = Vec::new();
    for (topic, (columns, rows)) in tables {
        let name = topic.trim_start_matches('/').replace('/', "_");
        let file = dir.join(format!(
            "{}.csv",
            if name.is_empty() { "root" } else { &name }
        ));
        let mut text = String::from("message");
        for c in &columns {
            text.push(',');
            text.push_str(&csv_field(c));
        }
        text.push('\n');
        for row in rows {
            text.push_str(&row["message"]);
            for c in &columns {
                text.push(',');
                text.push_str(&csv_field(row.get(c).map_or("", String::as_str)));
            }
            text.push('\n');
        }
        std::fs::write(&file, text).map_err(|e| write_err(&file, e))?;
        written.push(file);
    }
    Ok(Export {
        files: written,
        messages: rec.messages.len(),
        truncated: rec.truncated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flattens_nested_json() {
        let v = serde_json::json!({"t": 1.5, "drones": [{"name": "cf1", "p": [1, 2]}], "e": "a,b"});
        let mut out = Vec::new();
        flatten("", &v, &mut out);
        assert!(out.contains(&("drones.0.p.1".to_string(), "2".to_string())));
        assert!(out.contains(&("drones.0.name".to_string(), "cf1".to_string())));
        assert_eq!(csv_field("a,b"), "\"a,b\"");
    }
}
