//! The report folder of an experiment (`simulate`, `evaluate`, `compare`): new, empty, or an earlier
//! report of the same experiment, never a folder of someone else's files.
//!
//! A report is written into a folder of fixed names (`report.md`, `report.json`, figures) and, for
//! `evaluate` and `compare`, of names taken from the held-out frames. Written into a folder that
//! holds other files it would overwrite a `report.md` of the user's; rerun on other images into its
//! own earlier folder it would leave the earlier run's frames beside the new ones, looking like part
//! of the new report. So [`ReportDir::open`] accepts a folder only when it is missing, empty, or holds
//! an earlier report of the same experiment (its `report.json` names the experiment); it creates
//! nothing, so a refused run leaves nothing behind. Every file of the report is named through
//! [`ReportDir::file`], listed in the new `report.json` (`"files"`, relative paths), and
//! [`ReportDir::sweep`] then removes the files the earlier report listed that this one did not write.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};

/// The name of the report's machine-readable summary, which also lists its files.
pub const REPORT_JSON: &str = "report.json";

/// A report folder checked for an experiment, and the files written into it.
#[derive(Debug)]
pub struct ReportDir {
    root: PathBuf,
    earlier: Vec<PathBuf>,
    written: BTreeSet<PathBuf>,
    /// Whether the folder was missing or empty when opened: a run that fails takes back what it
    /// wrote ([`ReportDir::abandon`]).
    fresh: bool,
    /// Subfolders made through [`ReportDir::create`].
    folders: BTreeSet<PathBuf>,
}

impl ReportDir {
    /// Checks `root` for a report of `experiment` (see the module documentation); creates nothing.
    pub fn open(root: &Path, experiment: &str) -> Result<Self> {
        let mut fresh = true;
        let earlier = match std::fs::read_dir(root) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) if e.kind() == std::io::ErrorKind::NotADirectory => {
                return Err(Error::invalid(
                    root.display().to_string(),
                    "is a file, not a report folder",
                ))
            }
            Err(e) => return Err(Error::io(root, e)),
            Ok(mut entries) => {
                if entries.next().is_none() {
                    Vec::new()
                } else {
                    fresh = false;
                    earlier_files(root, experiment)?
                }
            }
        };
        Ok(ReportDir {
            root: root.to_path_buf(),
            earlier,
            written: BTreeSet::new(),
            fresh,
            folders: BTreeSet::new(),
        })
    }

    /// Takes back a failed run's report: in a folder that was missing or empty, the files written so
    /// far and the folders left empty, the folder itself included, so the run leaves nothing behind
    /// and the same command can be run again into it. An earlier report's folder is left as it is
    /// (its `report.json` still lists what it holds).
    pub fn abandon(self) {
        if !self.fresh {
            return;
        }
        let mut folders = self.folders.clone();
        for rel in &self.written {
            let _ = std::fs::remove_file(self.root.join(rel));
            let mut parent = rel.parent();
            while let Some(p) = parent.filter(|p| !p.as_os_str().is_empty()) {
                folders.insert(p.to_path_buf());
                parent = p.parent();
            }
        }
        // Deepest first; only empty folders go (remove_dir refuses the others).
        for folder in folders.iter().rev() {
            let _ = std::fs::remove_dir(self.root.join(folder));
        }
        let _ = std::fs::remove_dir(&self.root);
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The path of the report's file `relative` (a path under the folder), recorded as written.
    pub fn file(&mut self, relative: impl AsRef<Path>) -> PathBuf {
        let relative = relative.as_ref();
        self.written.insert(relative.to_path_buf());
        self.root.join(relative)
    }

    /// Creates the folder and its subfolder `relative` ("" for the folder itself).
    pub fn create(&mut self, relative: impl AsRef<Path>) -> Result<PathBuf> {
        let relative = relative.as_ref();
        if !relative.as_os_str().is_empty() {
            self.folders.insert(relative.to_path_buf());
        }
        let dir = self.root.join(relative);
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        Ok(dir)
    }

    /// The files recorded so far (with `report.json` itself), as `report.json` lists them: relative
    /// paths with `/` between components.
    pub fn listing(&self) -> Vec<String> {
        let mut all = self.written.clone();
        all.insert(PathBuf::from(REPORT_JSON));
        all.iter()
            .map(|p| {
                p.components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect::<Vec<_>>()
                    .join("/")
            })
            .collect()
    }

    /// Removes the files of the earlier report that this one did not write (call once the new
    /// `report.json` is in place). Returns them.
    pub fn sweep(self) -> Result<Vec<PathBuf>> {
        let mut removed = Vec::new();
        for rel in self.earlier {
            if self.written.contains(&rel) || rel == Path::new(REPORT_JSON) {
                continue;
            }
            let path = self.root.join(&rel);
            match std::fs::symlink_metadata(&path) {
                Ok(m) if m.is_file() => {
                    std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
                    removed.push(path);
                }
                // Gone already, or no longer a plain file: nothing of the report's to remove.
                _ => {}
            }
        }
        Ok(removed)
    }
}

/// The files an earlier report of `experiment` in `root` lists, or an error naming why `root` is not
/// one.
fn earlier_files(root: &Path, experiment: &str) -> Result<Vec<PathBuf>> {
    let refuse = |why: &str| {
        Error::invalid(
            root.display().to_string(),
            format!(
                "the report folder already holds files and {why}: give a new or empty folder \
                 (a report written there could overwrite files of yours, or leave an earlier \
                 run's frames beside its own)"
            ),
        )
    };
    let json = root.join(REPORT_JSON);
    let text = match std::fs::read_to_string(&json) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(refuse(&format!("no {REPORT_JSON}")))
        }
        Err(e) => return Err(Error::io(&json, e)),
    };
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|_| refuse(&format!("its {REPORT_JSON} is not a plumbline report")))?;
    match v.get("experiment").and_then(|e| e.as_str()) {
        Some(e) if e == experiment => {}
        Some(other) => {
            return Err(refuse(&format!(
                "holds a report of `{other}`, not of `{experiment}`"
            )))
        }
        None => {
            return Err(refuse(&format!(
                "its {REPORT_JSON} is not a plumbline `{experiment}` report"
            )))
        }
    }
    // Reports written before the listing have none: nothing of theirs is swept.
    let listed = v.get("files").and_then(|f| f.as_array());
    Ok(listed
        .into_iter()
        .flatten()
        .filter_map(|f| f.as_str())
        .map(PathBuf::from)
        .filter(|p| inside(p))
        .collect())
}

/// Whether `p` is a relative path that stays inside the folder (no root, no `..`).
fn inside(p: &Path) -> bool {
    !p.as_os_str().is_empty() && p.components().all(|c| matches!(c, Component::Normal(_)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "plumbline-report-dir-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch folder");
        d
    }

    #[test]
    fn missing_and_empty_folders_are_accepted() {
        let d = scratch("empty");
        assert!(ReportDir::open(&d.join("new"), "compare").is_ok());
        assert!(ReportDir::open(&d, "compare").is_ok());
        assert!(!d.join("new").exists(), "open creates nothing");
    }

    #[test]
    fn foreign_files_and_other_experiments_are_refused() {
        let d = scratch("foreign");
        std::fs::write(d.join("report.md"), "my notes").expect("write");
        let e = ReportDir::open(&d, "compare")
            .expect_err("foreign folder")
            .to_string();
        assert!(e.contains("no report.json"), "{e}");
        std::fs::write(d.join(REPORT_JSON), r#"{"experiment": "evaluate"}"#).expect("write");
        let e = ReportDir::open(&d, "compare")
            .expect_err("other experiment")
            .to_string();
        assert!(e.contains("report of `evaluate`"), "{e}");
        std::fs::write(d.join(REPORT_JSON), "{ not json").expect("write");
        assert!(ReportDir::open(&d, "compare").is_err());
        let file = d.join("report.md");
        let e = ReportDir::open(&file, "compare")
            .expect_err("a file")
            .to_string();
        assert!(e.contains("is a file"), "{e}");
    }

    #[test]
    fn sweep_removes_only_the_earlier_reports_stale_files() {
        let d = scratch("sweep");
        std::fs::create_dir_all(d.join("proposed")).expect("dir");
        for f in ["proposed/a.jpg", "proposed/b.jpg", "keep.txt", "report.md"] {
            std::fs::write(d.join(f), "x").expect("write");
        }
        std::fs::write(
            d.join(REPORT_JSON),
            r#"{"experiment": "compare", "files": ["proposed/a.jpg", "proposed/b.jpg",
                "report.md", "../outside.txt", "/etc/passwd", "report.json"]}"#,
        )
        .expect("write");
        let mut r = ReportDir::open(&d, "compare").expect("earlier report");
        let b = r.file("proposed/b.jpg");
        assert_eq!(b, d.join("proposed/b.jpg"));
        r.file("report.md");
        assert_eq!(
            r.listing(),
            vec!["proposed/b.jpg", "report.json", "report.md"]
        );
        let removed = r.sweep().expect("sweep");
        assert_eq!(removed, vec![d.join("proposed/a.jpg")]);
        assert!(d.join("proposed/b.jpg").exists() && d.join("keep.txt").exists());
        assert!(d.join(REPORT_JSON).exists());
    }
}
