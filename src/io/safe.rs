//! The output policy and safe writes: nothing a user gives can make plumbline overwrite an input or
//! leave half a file or a temporary file behind.
//!
//! * [`check_outputs`]: every command declares its inputs (files and folders) and its outputs before
//!   any work starts; an output that *is* an input (the same file, through `.`, `..`, symlinks or a hard
//!   link: compared by device and inode), *lies inside* an input folder, or *is a folder holding* an
//!   input is refused, and so are two outputs that are one file.
//! * [`write_atomic`] / [`write_atomic_all`]: each output is written to a temporary file created
//!   exclusively (`O_EXCL`: a planted file or symlink of that name is never followed or reused) in the
//!   target's folder, synced, renamed into place, and the folder synced. Several files written together
//!   (a frame and its homography sidecar) are renamed under one lock, and removed again if any of them
//!   fails, so they appear together or not at all.
//! * Temporaries in flight are registered; [`remove_pending_temporaries`] removes them (the command-line
//!   tool calls it from its SIGINT / SIGTERM handler, after waiting for a commit in progress), and the
//!   first write into a folder removes the stale temporaries of earlier runs that were killed.

use std::collections::HashSet;
use std::io::Write;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock};

use crate::error::{Error, Result};

/// The marker in every temporary file's name: `.<name>.plumbline-<pid>-<n>.tmp`.
pub const TEMP_MARKER: &str = ".plumbline-";
/// The temporary files' extension.
const TEMP_SUFFIX: &str = ".tmp";

/// Temporaries of this process not yet renamed into place, and the folders already swept for stale
/// temporaries of dead processes.
#[derive(Default)]
struct Registry {
    pending: Vec<PathBuf>,
    swept: HashSet<PathBuf>,
    /// Set by [`remove_pending_temporaries`]: the process is stopping, and no temporary is created
    /// any more (one created between the removal and the exit was left behind).
    closed: bool,
}

/// The temporaries this process has made and not yet put in place or removed.
static REGISTRY: OnceLock<Mutex<Registry>> = OnceLock::new();

fn registry() -> MutexGuard<'static, Registry> {
    let m = REGISTRY.get_or_init(|| Mutex::new(Registry::default()));
    // A panic while the lock was held cannot leave the registry inconsistent (it only holds paths).
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Removes this process's temporary files still in flight; returns how many were removed. Waits for
/// a group of renames in progress to finish first, so a frame never loses its sidecar. The process is
/// taken to be stopping: from then on no temporary is created (a write in flight on another thread
/// fails instead of leaving one behind at the exit).
pub fn remove_pending_temporaries() -> usize {
    let mut reg = registry();
    reg.closed = true;
    let pending = std::mem::take(&mut reg.pending);
    pending
        .iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}

/// A file's identity: device and inode (hard links and bind mounts share it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FileId(u64, u64);

/// The identity of the file `path` names, through links (`None` where it cannot be read, and off
/// Unix).
#[cfg(unix)]
pub fn file_id(path: &Path) -> Option<FileId> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path)
        .ok()
        .map(|m| FileId(m.dev(), m.ino()))
}

/// The identity of the file `path` names (`None` off Unix).
#[cfg(not(unix))]
pub fn file_id(_path: &Path) -> Option<FileId> {
    None
}

/// `path` made absolute and cleaned: symlinks resolved in the longest prefix that exists, `.` and
/// `..` applied to the rest.
pub(crate) fn resolve(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    };
    if let Ok(c) = std::fs::canonicalize(&abs) {
        return c;
    }
    // The longest existing prefix, canonicalised, then the rest applied lexically.
    let parts: Vec<Component<'_>> = abs.components().collect();
    for split in (0..parts.len()).rev() {
        let head: PathBuf = parts[..split].iter().collect();
        if let Ok(mut c) = std::fs::canonicalize(&head) {
            for part in &parts[split..] {
                match part {
                    Component::ParentDir => {
                        c.pop();
                    }
                    Component::CurDir => {}
                    other => c.push(other.as_os_str()),
                }
            }
            return c;
        }
    }
    abs
}

/// An input or output as the policy sees it: resolved path and, when it exists, its identity.
struct Place {
    given: PathBuf,
    path: PathBuf,
    /// Where the name itself lies: its folder resolved, its last component not (a symbolic link's
    /// own place, which a rename onto that name would replace; `path` for anything else).
    entry: PathBuf,
    id: Option<FileId>,
    is_dir: bool,
}

impl Place {
    fn new(p: &Path) -> Self {
        let path = resolve(p);
        let entry = match (p.parent(), p.file_name()) {
            (Some(dir), Some(name)) => {
                let dir = if dir.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    dir
                };
                resolve(dir).join(name)
            }
            _ => path.clone(),
        };
        Place {
            given: p.to_path_buf(),
            id: file_id(&path),
            is_dir: path.is_dir(),
            entry,
            path,
        }
    }

    /// Whether `self`'s name (a symbolic link, say, wherever it points) lies inside `other`.
    fn entry_within(&self, other: &Place) -> bool {
        lies_within(&self.entry, other)
    }

    /// Whether `self` is `other` or lies inside it (by path, or by the identity of an ancestor).
    fn within(&self, other: &Place) -> bool {
        lies_within(&self.path, other)
    }
}

/// Whether `path` is `other` or lies inside it (by path, or by the identity of an ancestor).
fn lies_within(path: &Path, other: &Place) -> bool {
    if path.starts_with(&other.path) {
        return true;
    }
    let Some(target) = other.id else {
        return false;
    };
    let mut at = Some(path);
    while let Some(p) = at {
        if file_id(p) == Some(target) {
            return true;
        }
        at = p.parent();
    }
    false
}

/// Refuses, before any work starts, an output that is an input, lies inside an input folder or is a
/// folder holding an input, and two outputs that are one file. Inputs that do not exist are skipped
/// (reading them fails later with its own error).
pub fn check_outputs(inputs: &[&Path], outputs: &[&Path]) -> Result<()> {
    let ins: Vec<Place> = inputs
        .iter()
        .filter(|p| p.exists())
        .map(|p| Place::new(p))
        .collect();
    let outs: Vec<Place> = outputs.iter().map(|p| Place::new(p)).collect();
    for o in &outs {
        let refuse = |why: String| Error::invalid(o.given.display().to_string(), why);
        if let Ok(m) = std::fs::metadata(&o.path) {
            if !m.is_file() && !m.is_dir() {
                // Renaming onto a device, FIFO or socket would replace it (as root: /dev/null).
                return Err(refuse(
                    "is not a regular file (a device, FIFO or socket); outputs are written as files"
                        .into(),
                ));
            }
        }
        for i in &ins {
            let same = o.path == i.path || (o.id.is_some() && o.id == i.id);
            if same {
                return Err(refuse(format!(
                    "would overwrite the input {}; an input is never overwritten",
                    i.given.display()
                )));
            }
            if i.is_dir && o.within(i) {
                return Err(refuse(format!(
                    "lies inside the input folder {}; write outputs elsewhere",
                    i.given.display()
                )));
            }
            // A folder holding an input's name counts even where the name is a link to a file
            // elsewhere: an output written there under that name would replace the link.
            if i.within(o) || i.entry_within(o) {
                return Err(refuse(format!(
                    "is a folder holding the input {}; write outputs elsewhere",
                    i.given.display()
                )));
            }
        }
    }
    for (k, a) in outs.iter().enumerate() {
        if let Some(b) = outs[..k].iter().find(|b| b.path == a.path) {
            return Err(Error::invalid(
                a.given.display().to_string(),
                format!("is also given as the output {}", b.given.display()),
            ));
        }
    }
    Ok(())
}

/// Refuses, before any work starts, outputs that cannot be written as what they are: a file output
/// that is a folder or whose folder does not exist, and a folder output that is something else (it
/// is made where it does not exist). Found only when written, each of these failed after a first
/// output was already in place (a levelled frame written, then `--homography-out` a folder).
pub fn check_output_kinds(files: &[&Path], folders: &[&Path]) -> Result<()> {
    for f in files {
        if f.is_dir() {
            return Err(Error::io(
                *f,
                std::io::Error::new(
                    std::io::ErrorKind::IsADirectory,
                    "is a folder; this output is a file: give its file name",
                ),
            ));
        }
        parent_dir(f)?;
    }
    for d in folders {
        if d.exists() && !d.is_dir() {
            return Err(Error::io(
                *d,
                std::io::Error::new(
                    std::io::ErrorKind::NotADirectory,
                    "is not a folder; this output is a folder of files: give a folder (made where \
                     it does not exist)",
                ),
            ));
        }
    }
    Ok(())
}

/// The folder `path` is written into ("." for a bare name); it must exist.
pub(crate) fn parent_dir(path: &Path) -> Result<PathBuf> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        let (kind, why) = if dir.exists() {
            (std::io::ErrorKind::NotADirectory, "is not a folder")
        } else {
            (std::io::ErrorKind::NotFound, "does not exist")
        };
        return Err(Error::io(
            path,
            std::io::Error::new(kind, format!("output folder {} {why}", dir.display())),
        ));
    }
    Ok(dir)
}

/// Whether process `pid` is alive (Linux: `/proc/<pid>` exists; elsewhere assumed alive).
fn alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// Removes the temporaries that dead plumbline processes left in `dir` (once per folder per run).
fn sweep_stale(dir: &Path, reg: &mut Registry) {
    let key = resolve(dir);
    if !reg.swept.insert(key) {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = temp_pid(&name) else { continue };
        if pid != std::process::id() && !alive(pid) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Whether `name` is a temporary file's name (`.<name>.plumbline-<pid>-<n>.tmp`).
#[cfg(feature = "app")]
pub(crate) fn is_temporary(name: &str) -> bool {
    temp_pid(name).is_some()
}

/// The process id in a temporary file's name `.<name>.plumbline-<pid>-<n>.tmp`, if it is one.
fn temp_pid(name: &str) -> Option<u32> {
    let rest = name.strip_suffix(TEMP_SUFFIX)?;
    let at = rest.rfind(TEMP_MARKER)?;
    if !rest.starts_with('.') {
        return None;
    }
    let (pid, n) = rest[at + TEMP_MARKER.len()..].split_once('-')?;
    n.parse::<u64>().ok()?;
    pid.parse().ok()
}

/// Names tried for one temporary before giving up (each taken name is skipped, never reused).
const TEMP_ATTEMPTS: usize = 16;

/// Creates `.<name>.plumbline-<pid>-<n>.tmp` in `dir` with `O_CREAT | O_EXCL` (an existing file or
/// symlink of that name is skipped, never opened) and registers it in `reg`; refused once the
/// process is stopping.
fn create_exclusive(
    reg: &mut Registry,
    dir: &Path,
    name: &str,
) -> Result<(std::fs::File, PathBuf)> {
    static COUNT: AtomicU64 = AtomicU64::new(0);
    if reg.closed {
        return Err(Error::io(
            dir.join(name),
            std::io::Error::other("not written: plumbline is stopping"),
        ));
    }
    let mut last = None;
    for _ in 0..TEMP_ATTEMPTS {
        let n = COUNT.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!(
            ".{name}{TEMP_MARKER}{}-{n}{TEMP_SUFFIX}",
            std::process::id()
        ));
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
        {
            Ok(f) => {
                reg.pending.push(tmp.clone());
                return Ok((f, tmp));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some((tmp, e)),
            // Named by the output the user gave (a read-only folder, a full disk), not by the
            // temporary's hidden name.
            Err(e) => return Err(Error::io(dir.join(name), e)),
        }
    }
    match last {
        Some((tmp, e)) => Err(Error::io(&tmp, e)),
        None => Err(Error::io(
            dir,
            std::io::Error::other("no temporary file name was free"),
        )),
    }
}

/// What a file written here holds, written into its temporary in one go: runs of bytes one after
/// the other ([`Runs`]), or an encoder that makes its bytes as it writes them (a PNG compressed row
/// by row, `crate::image::Encoded`), so that no encoded copy of a frame is held in memory.
pub trait Contents {
    /// Writes the whole file into `w`.
    fn write_into(&self, w: &mut dyn Write) -> std::io::Result<()>;
}

/// A file given as runs of bytes written one after the other (a PNM header and the frame's own
/// samples), so that no run is copied to join them.
#[derive(Debug, Clone, Copy)]
pub struct Runs<'a>(pub &'a [&'a [u8]]);

impl Contents for Runs<'_> {
    fn write_into(&self, w: &mut dyn Write) -> std::io::Result<()> {
        self.0.iter().try_for_each(|p| w.write_all(p))
    }
}

/// Creates a fresh temporary file beside `path` exclusively, registers it and writes `contents`
/// into it (not yet synced).
fn write_temporary(
    path: &Path,
    dir: &Path,
    contents: &dyn Contents,
) -> Result<(std::fs::File, PathBuf)> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let (mut file, tmp) = {
        let mut reg = registry();
        sweep_stale(dir, &mut reg);
        create_exclusive(&mut reg, dir, &name)?
    };
    if let Err(e) = contents.write_into(&mut file) {
        discard(std::slice::from_ref(&tmp));
        return Err(Error::io(path, e));
    }
    Ok((file, tmp))
}

/// Removes temporaries and forgets them.
fn discard(tmps: &[PathBuf]) {
    let mut reg = registry();
    for t in tmps {
        let _ = std::fs::remove_file(t);
        reg.pending.retain(|p| p != t);
    }
}

/// Syncs a folder so that a rename into it survives a crash.
fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// A registered temporary file beside an output that another writer fills (a video that `ffmpeg`
/// encodes): [`Temporary::commit`] renames it over the output; dropped uncommitted, it is removed.
#[derive(Debug)]
pub struct Temporary {
    tmp: PathBuf,
    path: PathBuf,
    dir: PathBuf,
    committed: bool,
}

impl Temporary {
    /// Creates `.<name>.plumbline-<pid>-<n>.tmp` beside `path` exclusively and registers it.
    pub fn beside(path: &Path) -> Result<Self> {
        let dir = parent_dir(path)?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "output".into());
        let mut reg = registry();
        sweep_stale(&dir, &mut reg);
        let (file, tmp) = create_exclusive(&mut reg, &dir, &name)?;
        drop(file);
        Ok(Temporary {
            tmp,
            path: path.to_path_buf(),
            dir,
            committed: false,
        })
    }

    /// The temporary's path, for the writer.
    pub fn temp_path(&self) -> &Path {
        &self.tmp
    }

    /// Renames the filled temporary over the output.
    pub fn commit(mut self) -> Result<()> {
        let mut reg = registry();
        std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::io(&self.path, e))?;
        reg.pending.retain(|p| p != &self.tmp);
        drop(reg);
        sync_dir(&self.dir);
        self.committed = true;
        Ok(())
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        if !self.committed {
            discard(std::slice::from_ref(&self.tmp));
        }
    }
}

/// Writes `bytes` to `path` atomically: whole or absent, never through a planted symlink.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_all(&[(path, bytes)])
}

/// Writes several files so that they appear together or not at all (a frame and its sidecar): all
/// temporaries are written and synced first, then renamed under one lock; if a rename fails, the files
/// already renamed by this call are removed again.
pub fn write_atomic_all(files: &[(&Path, &[u8])]) -> Result<()> {
    let parts: Vec<[&[u8]; 1]> = files.iter().map(|(_, b)| [*b]).collect();
    let files: Vec<(&Path, &[&[u8]])> = files
        .iter()
        .zip(&parts)
        .map(|((p, _), b)| (*p, b.as_slice()))
        .collect();
    write_atomic_parts(&files)
}

/// [`write_atomic_all`] of files each given as runs of bytes written one after the other (a PNM
/// header and the frame's samples, see [`crate::image::encode_file`]), so no run is copied to join them.
pub fn write_atomic_parts(files: &[(&Path, &[&[u8]])]) -> Result<()> {
    stage_atomic_parts(files)?.commit()
}

/// [`write_atomic_all`] of files given as [`Contents`] (an encoded frame beside its sidecar).
pub fn write_atomic_contents(files: &[(&Path, &dyn Contents)]) -> Result<()> {
    stage_atomic(files)?.commit()
}

/// [`stage_atomic`] of files each given as runs of bytes.
pub fn stage_atomic_parts(files: &[(&Path, &[&[u8]])]) -> Result<Staged> {
    let runs: Vec<Runs<'_>> = files.iter().map(|(_, parts)| Runs(parts)).collect();
    let files: Vec<(&Path, &dyn Contents)> = files
        .iter()
        .zip(&runs)
        .map(|((path, _), r)| (*path, r as &dyn Contents))
        .collect();
    stage_atomic(&files)
}

/// Writes each file's contents to a fresh temporary beside it and returns them staged: not yet
/// synced nor in place. [`Staged::commit`] puts them in place together, as [`write_atomic_parts`]
/// does, and may run on another thread, so that one file's sync overlaps the next one's writing
/// (the batch does this). If any file cannot be written, the temporaries already written are removed.
pub fn stage_atomic(files: &[(&Path, &dyn Contents)]) -> Result<Staged> {
    let mut staged = Staged {
        files: Vec::with_capacity(files.len()),
        committed: false,
    };
    for (path, contents) in files {
        // An error drops `staged`, which removes what it holds.
        let dir = parent_dir(path)?;
        let (file, tmp) = write_temporary(path, &dir, *contents)?;
        staged.files.push(StagedFile {
            path: path.to_path_buf(),
            dir,
            tmp,
            file,
        });
    }
    Ok(staged)
}

/// Files written to registered temporaries beside their targets by [`stage_atomic`], not yet
/// in place; dropped uncommitted, the temporaries are removed.
#[derive(Debug)]
#[must_use = "staged files are removed unless committed"]
pub struct Staged {
    files: Vec<StagedFile>,
    committed: bool,
}

/// One file of a [`Staged`] group.
#[derive(Debug)]
struct StagedFile {
    path: PathBuf,
    dir: PathBuf,
    tmp: PathBuf,
    file: std::fs::File,
}

impl Staged {
    /// Syncs every temporary, renames them all into place under one lock (if a rename fails, the
    /// files already renamed by this call are removed again and the rest discarded) and syncs their
    /// folders: the files appear together or not at all.
    pub fn commit(self) -> Result<()> {
        self.commit_with(|| ())
    }

    /// [`Staged::commit`], running `after` once the files are in place, still under the lock that
    /// a signal's handler waits for: what records them (a batch report's line) is written before
    /// the run can stop, so no file is in place without its record.
    pub fn commit_with<T>(mut self, after: impl FnOnce() -> T) -> Result<T> {
        for f in &self.files {
            // An error drops `self`, which removes the temporaries.
            f.file.sync_all().map_err(|e| Error::io(&f.path, e))?;
        }
        let tmps: Vec<&PathBuf> = self.files.iter().map(|f| &f.tmp).collect();
        let mut reg = registry();
        let mut failed = None;
        for (k, f) in self.files.iter().enumerate() {
            if let Err(e) = std::fs::rename(&f.tmp, &f.path) {
                for done in &self.files[..k] {
                    let _ = std::fs::remove_file(&done.path);
                }
                for rest in &self.files[k..] {
                    let _ = std::fs::remove_file(&rest.tmp);
                }
                failed = Some(Error::io(&f.path, e));
                break;
            }
        }
        reg.pending.retain(|p| !tmps.contains(&p));
        self.committed = true;
        if let Some(e) = failed {
            return Err(e);
        }
        let done = after();
        drop(reg);
        let mut synced: Vec<&PathBuf> = Vec::new();
        for f in &self.files {
            if !synced.contains(&&f.dir) {
                sync_dir(&f.dir);
                synced.push(&f.dir);
            }
        }
        Ok(done)
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let tmps: Vec<PathBuf> = self.files.iter().map(|f| f.tmp.clone()).collect();
            discard(&tmps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("plumbline-safe-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("dir");
        d
    }

    #[test]
    fn staged_files_appear_only_when_committed_and_vanish_when_dropped() {
        let d = temp_dir("staged");
        let (a, b) = (d.join("frame.ppm"), d.join("frame.homography.json"));
        let temporaries = || {
            std::fs::read_dir(&d)
                .expect("dir")
                .filter(|e| {
                    e.as_ref()
                        .is_ok_and(|e| e.file_name().to_string_lossy().contains(TEMP_MARKER))
                })
                .count()
        };
        let staged =
            stage_atomic_parts(&[(&a, &[b"P5\n", b"12"]), (&b, &[b"{}"])]).expect("staged");
        assert!(!a.exists() && !b.exists());
        assert_eq!(temporaries(), 2);
        drop(staged);
        assert_eq!(temporaries(), 0);
        assert!(!a.exists() && !b.exists());
        let staged =
            stage_atomic_parts(&[(&a, &[b"P5\n", b"12"]), (&b, &[b"{}"])]).expect("staged");
        // Committed on another thread, as the batch does.
        std::thread::spawn(move || staged.commit())
            .join()
            .expect("thread")
            .expect("commit");
        assert_eq!(std::fs::read(&a).expect("a"), b"P5\n12");
        assert_eq!(std::fs::read(&b).expect("b"), b"{}");
        assert_eq!(temporaries(), 0);
        // What records them runs with both in place, under the lock a signal's handler waits
        // for (held: another thread cannot take it meanwhile).
        let staged = stage_atomic_parts(&[(&a, &[b"P5\n", b"34"])]).expect("staged");
        let seen = staged
            .commit_with(|| {
                let held =
                    std::thread::spawn(|| REGISTRY.get().is_some_and(|m| m.try_lock().is_err()))
                        .join()
                        .expect("thread");
                (std::fs::read(&a).expect("a"), held)
            })
            .expect("commit");
        assert_eq!(seen, (b"P5\n34".to_vec(), true));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn temporary_names_parse_back_to_their_pid() {
        assert_eq!(temp_pid(".a.png.plumbline-123-7.tmp"), Some(123));
        assert_eq!(temp_pid("a.png.plumbline-123-7.tmp"), None);
        assert_eq!(temp_pid(".a.png.tmp-123"), None);
        assert_eq!(temp_pid(".x.plumbline-12x-7.tmp"), None);
    }

    #[test]
    fn outputs_that_are_in_or_hold_inputs_are_refused() {
        let d = temp_dir("policy");
        let images = d.join("images");
        std::fs::create_dir_all(&images).expect("dir");
        let frame = images.join("a.png");
        std::fs::write(&frame, b"x").expect("frame");
        let link = d.join("link.png");
        std::fs::hard_link(&frame, &link).expect("hard link");
        let ok = d.join("out.json");
        assert!(check_outputs(&[&images], &[&ok]).is_ok());
        let dotted = images.join("..").join("images").join("a.png");
        for (out, why) in [
            (&frame, "lies inside"),
            (&dotted, "lies inside"),
            (&images.join("new.json"), "lies inside"),
            (&images.join("sub/new.json"), "lies inside"),
            (&d, "holding the input"),
        ] {
            let e = check_outputs(&[&images], &[out]).expect_err("refused");
            assert!(e.to_string().contains(why), "{out:?}: {e}");
        }
        let e = check_outputs(&[&frame], &[&dotted]).expect_err("through ..");
        assert!(e.to_string().contains("would overwrite the input"), "{e}");
        let e = check_outputs(&[&frame], &[&link]).expect_err("hard link");
        assert!(e.to_string().contains("would overwrite the input"), "{e}");
        #[cfg(target_os = "linux")]
        {
            let e = check_outputs(&[], &[Path::new("/dev/null")]).expect_err("a device");
            assert!(e.to_string().contains("not a regular file"), "{e}");
        }
        let e = check_outputs(&[], &[&ok, &d.join(".").join("out.json")]).expect_err("twice");
        assert!(e.to_string().contains("also given"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn writes_never_follow_a_planted_symlink_and_leave_no_temporaries() {
        let d = temp_dir("write");
        let victim = d.join("victim.txt");
        std::fs::write(&victim, b"keep").expect("victim");
        let target = d.join("out.txt");
        // Plant symlinks under every name this process could pick next.
        let pid = std::process::id();
        for n in 0..64 {
            let planted = d.join(format!(".out.txt{TEMP_MARKER}{pid}-{n}{TEMP_SUFFIX}"));
            #[cfg(unix)]
            std::os::unix::fs::symlink(&victim, &planted).expect("symlink");
        }
        let r = write_atomic(&target, b"new");
        // Either refused (the name was taken) or written elsewhere: the victim is untouched.
        assert_eq!(std::fs::read(&victim).expect("victim"), b"keep");
        if r.is_ok() {
            assert_eq!(std::fs::read(&target).expect("out"), b"new");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_group_appears_together_or_not_at_all_and_stale_temporaries_are_swept() {
        let d = temp_dir("group");
        let dead = d.join(format!(".x.png{TEMP_MARKER}999999999-0{TEMP_SUFFIX}"));
        std::fs::write(&dead, b"stale").expect("stale");
        let (a, b) = (d.join("x.png"), d.join("x.homography.json"));
        write_atomic_all(&[(&a, b"img"), (&b, b"h")]).expect("both");
        assert!(a.is_file() && b.is_file());
        assert!(!dead.exists(), "a dead run's temporary is swept");
        // The second target's folder is missing: neither file is written.
        let (c, e) = (d.join("y.png"), d.join("missing/y.json"));
        assert!(write_atomic_all(&[(&c, b"img"), (&e, b"h")]).is_err());
        assert!(!c.exists());
        let left: Vec<_> = std::fs::read_dir(&d)
            .expect("dir")
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains(TEMP_MARKER))
            .collect();
        assert!(left.is_empty(), "temporaries left: {left:?}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
