//! The trajectory folder of `astrodog serve --trajectories DIR`: the `*.json` files in
//! it (and in its subfolders) are listed at `/api/trajectories` and served at
//! `/api/trajectories/NAME`, for the page to replay.
//!
//! A name is resolved as the page's files are (`web_root`): percent-decoded once, `..`
//! refused, links followed, and the result must still lie under the folder's own
//! resolved path and end in `.json`.

use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use serde::Serialize;

use crate::error::ServerError;
use crate::web_root::{contained_file, safe_segments};

/// Where the served trajectory files are listed.
pub const TRAJECTORIES_PATH: &str = "/api/trajectories";

/// Subfolder depth listed below the folder.
const MAX_DEPTH: usize = 4;
/// Files listed at most (a folder of a huge sweep is cut, sorted by name).
const MAX_FILES: usize = 5000;

/// One listed file.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TrajectoryEntry {
    /// Path relative to the folder, `/`-separated.
    pub name: String,
    /// Where the page fetches it (the name percent-encoded).
    pub url: String,
    /// Size (bytes).
    pub bytes: u64,
    /// Last modification, seconds since the Unix epoch (0 when unknown).
    pub modified_s: u64,
}

/// The trajectory folder, resolved when the server starts.
#[derive(Clone, Debug)]
pub struct TrajectoryDir {
    root: PathBuf,
}

impl TrajectoryDir {
    /// The folder `dir`; refused when it does not exist or is not a folder.
    pub fn new(dir: &Path) -> Result<Self, ServerError> {
        let refuse = |reason: String| ServerError::TrajectoriesDir {
            path: dir.to_path_buf(),
            reason,
        };
        let root = dir.canonicalize().map_err(|e| {
            refuse(if e.kind() == std::io::ErrorKind::NotFound {
                "no such folder".into()
            } else {
                e.to_string()
            })
        })?;
        if !root.is_dir() {
            return Err(refuse("not a folder".into()));
        }
        std::fs::read_dir(&root).map_err(|e| refuse(e.to_string()))?;
        Ok(Self { root })
    }

    /// The `*.json` files under the folder, sorted by name; files that resolve outside
    /// it (links) and hidden entries are left out.
    pub fn list(&self) -> Vec<TrajectoryEntry> {
        let mut out = Vec::new();
        self.walk(&self.root, "", 0, &mut out);
        out.sort_by(|a, b| a.name.cmp(&b.name));
        out.truncate(MAX_FILES);
        out
    }

    fn walk(&self, dir: &Path, prefix: &str, depth: usize, out: &mut Vec<TrajectoryEntry>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            if out.len() >= MAX_FILES * 2 {
                return;
            }
            let Ok(name) = entry.file_name().into_string() else {
                continue;
            };
            if name.starts_with('.') {
                continue;
            }
            let path = entry.path();
            let rel = if prefix.is_empty() {
                name.clone()
            } else {
                format!("{prefix}/{name}")
            };
            if path.is_dir() {
                // a link to a folder outside is not followed
                let inside = path.canonicalize().is_ok_and(|p| p.starts_with(&self.root));
                if depth < MAX_DEPTH && inside {
                    self.walk(&path, &rel, depth + 1, out);
                }
                continue;
            }
            if !name.ends_with(".json") {
                continue;
            }
            let Some(file) = contained_file(&self.root, &path) else {
                continue;
            };
            let meta = std::fs::metadata(&file).ok();
            out.push(TrajectoryEntry {
                url: format!("{TRAJECTORIES_PATH}/{}", encode_path(&rel)),
                name: rel,
                bytes: meta.as_ref().map_or(0, |m| m.len()),
                modified_s: meta
                    .and_then(|m| m.modified().ok())
                    .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                    .map_or(0, |d| d.as_secs()),
            });
        }
    }

    /// The file a request path below `/api/trajectories/` names: a `*.json` file
    /// inside the folder after links are followed; `None` for anything else.
    pub fn resolve(&self, request_path: &str) -> Option<PathBuf> {
        let segments = safe_segments(request_path)?;
        if !segments.last()?.ends_with(".json") || segments.iter().any(|s| s.starts_with('.')) {
            return None;
        }
        let mut path = self.root.clone();
        path.extend(&segments);
        contained_file(&self.root, &path)
    }
}

/// Percent-encodes every byte of each segment but the unreserved ones.
fn encode_path(rel: &str) -> String {
    rel.split('/')
        .map(|seg| {
            seg.bytes()
                .map(|b| match b {
                    b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                        (b as char).to_string()
                    }
                    _ => format!("%{b:02X}"),
                })
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("/")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_encoded_segment_by_segment() {
        assert_eq!(encode_path("a b/c%.json"), "a%20b/c%25.json");
        assert_eq!(encode_path("runs/été.json"), "runs/%C3%A9t%C3%A9.json");
    }
}
