//! The page's folder: which request paths name a file in it, and which of the page's npm
//! packages are installed.
//!
//! A request path is percent-decoded once, here, refused if any segment is `..`, and
//! resolved with symbolic links followed; the result must still lie under the folder's
//! own resolved path, so a link inside the folder cannot serve a file outside it. Of
//! `node_modules/`, only the packages the page imports are served.

use std::path::{Path, PathBuf};

/// The npm packages the page imports (web/index.html's import map), each with a file it
/// loads: only these are served from `node_modules/`.
pub const PAGE_PACKAGES: [(&str, &str); 2] = [
    ("three", "build/three.module.js"),
    ("uplot", "dist/uPlot.esm.js"),
];

/// The served folder.
#[derive(Clone, Debug)]
pub struct WebRoot {
    /// As given, for messages.
    dir: PathBuf,
    /// Resolved (absolute, links followed).
    root: PathBuf,
}

impl WebRoot {
    /// The folder `dir`, resolved now.
    pub fn new(dir: &Path) -> std::io::Result<Self> {
        Ok(Self {
            dir: dir.to_path_buf(),
            root: dir.canonicalize()?,
        })
    }

    /// The file a request path names: inside the folder after links are followed, a
    /// directory standing for its `index.html`, and of `node_modules/` only the page's
    /// packages. `None` for anything else.
    pub fn resolve(&self, request_path: &str) -> Option<PathBuf> {
        let segments = safe_segments(request_path)?;
        if segments.first().map(String::as_str) == Some("node_modules") {
            let package = segments.get(1)?;
            if !PAGE_PACKAGES.iter().any(|(p, _)| p == package) {
                return None;
            }
        }
        let mut path = self.root.clone();
        path.extend(&segments);
        if path.is_dir() {
            path.push("index.html");
        }
        contained_file(&self.root, &path)
    }

    /// The page's packages that are not installed under `node_modules/`.
    pub fn missing_packages(&self) -> Vec<&'static str> {
        PAGE_PACKAGES
            .iter()
            .filter(|(p, file)| !self.root.join("node_modules").join(p).join(file).is_file())
            .map(|(p, _)| *p)
            .collect()
    }

    /// The command that installs the page's packages.
    pub fn install_command(&self) -> String {
        format!("npm ci --prefix {}", self.dir.display())
    }
}

/// The segments of a request path: percent-decoded once, empty and `.` segments
/// dropped; `None` when a segment is `..` or holds a backslash or NUL.
pub(crate) fn safe_segments(request_path: &str) -> Option<Vec<String>> {
    let decoded = percent_decode(request_path)?;
    let mut segments = Vec::new();
    for seg in decoded.split('/') {
        match seg {
            "" | "." => continue,
            ".." => return None,
            s if s.contains('\\') || s.contains('\0') => return None,
            s => segments.push(s.to_string()),
        }
    }
    Some(segments)
}

/// `path` resolved (links followed) when it is a file still under `root`, itself
/// resolved; `None` otherwise.
pub(crate) fn contained_file(root: &Path, path: &Path) -> Option<PathBuf> {
    let resolved = path.canonicalize().ok()?;
    (resolved.starts_with(root) && resolved.is_file()).then_some(resolved)
}

/// `%XX` escapes decoded; `None` when an escape is malformed or the result is not UTF-8.
fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            if !hex.bytes().all(|c| c.is_ascii_hexdigit()) {
                return None;
            }
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_are_decoded_once_and_bad_ones_refused() {
        assert_eq!(percent_decode("/a%2Fb").as_deref(), Some("/a/b"));
        assert_eq!(percent_decode("/%252e").as_deref(), Some("/%2e"));
        assert_eq!(percent_decode("/%zz"), None);
        assert_eq!(percent_decode("/%2"), None);
        assert_eq!(percent_decode("/%+1"), None);
        assert_eq!(percent_decode("/%ff"), None);
    }
}
