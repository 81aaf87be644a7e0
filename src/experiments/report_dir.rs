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
//!
//! A run stopped before its `report.json` (killed, out of power) would leave a folder that holds
//! files and no `report.json`, which the same command would then refuse. So while a run writes, the
//! folder holds [`PARTIAL_JSON`]: the experiment and every file the run has named so far (with the
//! earlier report's), rewritten as each is named and before it is written. [`ReportDir::open`]
//! takes such a folder as an earlier report of that experiment, and sweeps what the stopped run left
//! once the new report is in place; a finished or abandoned run removes the marker.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};

/// The name of the report's machine-readable summary, which also lists its files.
pub const REPORT_JSON: &str = "report.json";
/// The marker of a report being written (see the module documentation).
pub const PARTIAL_JSON: &str = "report.partial.json";

/// A report folder checked for an experiment, and the files written into it.
#[derive(Debug)]
pub struct ReportDir {
    root: PathBuf,
    experiment: String,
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
            // A name that is a link to nowhere: creating the folder would fail after the work.
            Err(e)
                if e.kind() == std::io::ErrorKind::NotFound
                    && std::fs::symlink_metadata(root).is_ok() =>
            {
                return Err(Error::invalid(
                    root.display().to_string(),
                    "is a symbolic link to nothing, not a report folder: remove it or give another",
                ))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) if e.kind() == std::io::ErrorKind::NotADirectory => {
                return Err(Error::invalid(
                    root.display().to_string(),
                    "is a file, not a report folder",
                ))
            }
            Err(e) => return Err(Error::io(root, e)),
            Ok(entries) => {
                // A temporary of a run stopped while it wrote its first file is nothing of a
                // report's (the first write into the folder sweeps it).
                let held = entries
                    .flatten()
                    .any(|e| !crate::io::is_temporary(&e.file_name().to_string_lossy()));
                if held {
                    fresh = false;
                    earlier_files(root, experiment)?
                } else {
                    Vec::new()
                }
            }
        };
        Ok(Self::with(root, experiment, earlier, fresh))
    }

    /// A report folder at `root` of `experiment` holding the `earlier` report's files, with nothing
    /// written yet.
    fn with(root: &Path, experiment: &str, earlier: Vec<PathBuf>, fresh: bool) -> Self {
        ReportDir {
            root: root.to_path_buf(),
            experiment: experiment.to_string(),
            earlier,
            written: BTreeSet::new(),
            fresh,
            folders: BTreeSet::new(),
        }
    }

    /// `root` taken as an earlier report of `experiment` that lists no files (one written before
    /// reports listed theirs, which its caller recognised): nothing of it is swept, its files are
    /// rewritten.
    pub fn open_earlier(root: &Path, experiment: &str) -> Self {
        Self::with(root, experiment, Vec::new(), false)
    }

    /// Takes back a failed run's report: in a folder that was missing or empty, the files written so
    /// far and the folders left empty, the folder itself included, so the run leaves nothing behind
    /// and the same command can be run again into it. An earlier report's folder is left as it is
    /// (its `report.json` still lists what it holds).
    pub fn abandon(self) {
        if !self.fresh {
            // The files this run added beside the earlier report go; those it rewrote stay,
            // listed by the earlier report.
            for rel in self
                .written
                .difference(&self.earlier.iter().cloned().collect())
            {
                let _ = std::fs::remove_file(self.root.join(rel));
            }
            // An earlier run stopped while it wrote has only the marker to list its files.
            if self.root.join(REPORT_JSON).exists() {
                let _ = std::fs::remove_file(self.root.join(PARTIAL_JSON));
            }
            return;
        }
        let _ = std::fs::remove_file(self.root.join(PARTIAL_JSON));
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

    /// The path of the report's file `relative` (a path under the folder), recorded as written, and
    /// in [`PARTIAL_JSON`] before the caller writes it (the folder is created for that).
    pub fn file(&mut self, relative: impl AsRef<Path>) -> Result<PathBuf> {
        let relative = relative.as_ref();
        if self.written.insert(relative.to_path_buf()) && relative != Path::new(REPORT_JSON) {
            self.mark_partial()?;
        }
        Ok(self.root.join(relative))
    }

    /// Writes [`PARTIAL_JSON`]: the experiment, and the files of the earlier report and of this run.
    fn mark_partial(&mut self) -> Result<()> {
        std::fs::create_dir_all(&self.root).map_err(|e| Error::io(&self.root, e))?;
        let mut files: BTreeSet<String> = self.listing().into_iter().collect();
        files.extend(self.earlier.iter().map(|p| slashed(p)));
        files.remove(REPORT_JSON);
        let js = serde_json::json!({
            "experiment": self.experiment,
            "complete": false,
            "files": files,
        });
        crate::io::write_atomic(&self.root.join(PARTIAL_JSON), &crate::io::json_text(&js))
    }

    /// Creates the folder and its subfolder `relative` ("" for the folder itself), the folder's
    /// [`PARTIAL_JSON`] first: a run stopped after it made a subfolder leaves a folder the next
    /// run takes.
    pub fn create(&mut self, relative: impl AsRef<Path>) -> Result<PathBuf> {
        let relative = relative.as_ref();
        self.mark_partial()?;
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
        all.iter().map(|p| slashed(p)).collect()
    }

    /// Removes the files of the earlier report that this one did not write (call once the new
    /// `report.json` is in place). Returns them.
    pub fn sweep(self) -> Result<Vec<PathBuf>> {
        let marker = self.root.join(PARTIAL_JSON);
        match std::fs::remove_file(&marker) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(Error::io(&marker, e))
            }
            _ => {}
        }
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

/// `p`'s components with `/` between them, as `report.json` lists files.
fn slashed(p: &Path) -> String {
    p.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// The files an earlier report of `experiment` in `root` lists (its `report.json`, and the
/// [`PARTIAL_JSON`] of a run stopped while it wrote), or an error naming why `root` is not one.
fn earlier_files(root: &Path, experiment: &str) -> Result<Vec<PathBuf>> {
    let mut files = BTreeSet::new();
    let mut found = false;
    for name in [REPORT_JSON, PARTIAL_JSON] {
        if let Some(listed) = listed_files(root, name, experiment)? {
            found = true;
            files.extend(listed);
        }
    }
    if !found {
        return Err(refusal(root, &format!("no {REPORT_JSON}")));
    }
    Ok(files.into_iter().collect())
}

/// The refusal of a folder that holds files and is no report of the experiment, for `why`.
fn refusal(root: &Path, why: &str) -> Error {
    Error::invalid(
        root.display().to_string(),
        format!(
            "the report folder already holds files and {why}: give a new or empty folder \
             (a report written there could overwrite files of yours, or leave an earlier \
             run's frames beside its own)"
        ),
    )
}

/// The files that `root`'s summary `name` (`report.json` or [`PARTIAL_JSON`]) of `experiment`
/// lists; `None` when there is no such file.
fn listed_files(root: &Path, name: &str, experiment: &str) -> Result<Option<Vec<PathBuf>>> {
    let refuse = |why: &str| refusal(root, why);
    let json = root.join(name);
    let text = match std::fs::read_to_string(&json) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(&json, e)),
    };
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|_| refuse(&format!("its {name} is not a plumbline report")))?;
    match v.get("experiment").and_then(|e| e.as_str()) {
        Some(e) if e == experiment => {}
        Some(other) => {
            return Err(refuse(&format!(
                "holds a report of `{other}`, not of `{experiment}`"
            )))
        }
        None => {
            return Err(refuse(&format!(
                "its {name} is not a plumbline `{experiment}` report"
            )))
        }
    }
    // Reports written before the listing have none: nothing of theirs is swept.
    let listed = v.get("files").and_then(|f| f.as_array());
    Ok(Some(
        listed
            .into_iter()
            .flatten()
            .filter_map(|f| f.as_str())
            .map(PathBuf::from)
            .filter(|p| inside(p))
            .collect(),
    ))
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
        let b = r.file("proposed/b.jpg").expect("file");
        assert_eq!(b, d.join("proposed/b.jpg"));
        r.file("report.md").expect("file");
        assert_eq!(
            r.listing(),
            vec!["proposed/b.jpg", "report.json", "report.md"]
        );
        let removed = r.sweep().expect("sweep");
        assert_eq!(removed, vec![d.join("proposed/a.jpg")]);
        assert!(d.join("proposed/b.jpg").exists() && d.join("keep.txt").exists());
        assert!(d.join(REPORT_JSON).exists());
    }

    #[test]
    fn a_run_stopped_while_it_wrote_leaves_a_folder_the_next_run_takes() {
        let d = scratch("partial").join("out");
        let mut r = ReportDir::open(&d, "evaluate").expect("new folder");
        r.create("overlays").expect("create");
        let a = r.file("overlays/a_before.png").expect("file");
        std::fs::write(&a, "x").expect("write");
        let marker: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(PARTIAL_JSON)).expect("marker"))
                .expect("json");
        assert_eq!(marker["experiment"], "evaluate");
        assert_eq!(
            marker["files"],
            serde_json::json!(["overlays/a_before.png"])
        );
        drop(r); // stopped: neither sweep nor abandon ran
        let e = ReportDir::open(&d, "compare").expect_err("other experiment");
        assert!(e.to_string().contains("report of `evaluate`"), "{e}");
        let mut again = ReportDir::open(&d, "evaluate").expect("the stopped run's folder");
        again.file("report.md").expect("file");
        std::fs::write(d.join("report.md"), "r").expect("write");
        std::fs::write(d.join(REPORT_JSON), r#"{"experiment": "evaluate"}"#).expect("write");
        let removed = again.sweep().expect("sweep");
        assert_eq!(removed, vec![a]);
        assert!(
            !d.join(PARTIAL_JSON).exists(),
            "a finished run removes the marker"
        );
    }

    #[test]
    fn an_abandoned_run_removes_its_marker() {
        let d = scratch("abandon").join("out");
        let mut r = ReportDir::open(&d, "compare").expect("new folder");
        std::fs::write(r.file("report.md").expect("file"), "x").expect("write");
        r.abandon();
        assert!(!d.exists(), "a fresh folder goes with the failed run");
        // Into a stopped run's folder: the files it added go, the marker that lists the
        // earlier ones stays.
        let mut r = ReportDir::open(&d, "compare").expect("new folder");
        std::fs::write(r.file("a.png").expect("file"), "x").expect("write");
        drop(r);
        let mut r = ReportDir::open(&d, "compare").expect("stopped run's folder");
        std::fs::write(r.file("b.png").expect("file"), "x").expect("write");
        r.abandon();
        assert!(d.join("a.png").exists() && !d.join("b.png").exists());
        assert!(ReportDir::open(&d, "compare").is_ok());
    }

    #[test]
    fn a_run_stopped_before_its_first_file_leaves_a_folder_the_next_run_takes() {
        let d = scratch("first").join("out");
        // Stopped after making its first subfolder: the marker came first.
        let mut r = ReportDir::open(&d, "compare").expect("new folder");
        r.create("overlays").expect("create");
        assert!(
            d.join(PARTIAL_JSON).is_file(),
            "the marker before the subfolder"
        );
        drop(r);
        assert!(ReportDir::open(&d, "compare").is_ok());
        // Stopped while writing the marker: only its temporary is there.
        let t = scratch("first-tmp").join("out");
        std::fs::create_dir_all(&t).expect("dir");
        std::fs::write(t.join(".report.partial.json.plumbline-99999-0.tmp"), "{").expect("tmp");
        assert!(ReportDir::open(&t, "compare").is_ok());
    }
}
