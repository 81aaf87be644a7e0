//! Helpers for integration tests that run the real `plumbline` binary on real files.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A fresh folder under the system temp dir, removed when dropped.
pub struct TempDir(PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        static COUNT: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "plumbline-test-{tag}-{}-{}",
            std::process::id(),
            COUNT.fetch_add(1, Ordering::SeqCst)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create temp dir");
        TempDir(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }

    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.join(name);
        std::fs::write(&p, text).expect("write test file");
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs `plumbline` with `args` in `cwd`.
pub fn plumbline(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_plumbline"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run plumbline")
}

/// Asserts a run succeeded, showing its stderr otherwise.
pub fn assert_success(out: &Output) {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Asserts a run failed cleanly: non-zero, not a panic, exactly one line on stderr containing
/// every needle. Returns that line.
pub fn assert_clean_failure(out: &Output, needles: &[&str]) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let code = out.status.code();
    assert!(
        code.is_some() && code != Some(0),
        "expected failure, got {code:?}; stderr: {stderr}"
    );
    assert_ne!(code, Some(101), "panicked: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line on stderr, got: {stderr}");
    for n in needles {
        assert!(lines[0].contains(n), "stderr {:?} lacks {n:?}", lines[0]);
    }
    lines[0].to_string()
}

/// Opens the GPU; `None` (skip) only when the test command did not promise a Vulkan driver
/// (`PLUMBLINE_REQUIRE_GPU` set: no adapter is a failure).
pub fn gpu() -> Option<plumbline::gpu::GpuContext> {
    match plumbline::gpu::GpuContext::new_headless() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var_os("PLUMBLINE_REQUIRE_GPU").is_some() {
                panic!("PLUMBLINE_REQUIRE_GPU is set but no GPU adapter opened: {e}");
            }
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}
