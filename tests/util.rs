//! Helpers for the integration tests: temporary folders, the GPU, and [`Cmd`], a builder for runs
//! of the real `plumbline` binary on real files together with the checks made on those runs.

use std::ffi::{OsStr, OsString};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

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

/// A run of `plumbline`, built up argument by argument and finished by [`Cmd::run`], [`Cmd::ok`]
/// or [`Cmd::fails`].
///
/// Arguments reach the command line in the order they were added, except those added with
/// [`Cmd::trailing`] (positional image lists), which always come after all the others. The
/// constructors below ([`Cmd::correct`], [`Cmd::detect`], ...) hold the flag groups that many tests
/// share, so a test adds only what differs.
#[derive(Clone, Debug)]
pub struct Cmd {
    dir: PathBuf,
    args: Vec<OsString>,
    trailing: Vec<OsString>,
    env: Vec<(OsString, OsString)>,
}

/// `plumbline` with no arguments yet, to run in `dir`.
pub fn plumbline(dir: &Path) -> Cmd {
    Cmd::new(dir)
}

impl Cmd {
    /// `plumbline` with no arguments yet, to run in `dir`.
    pub fn new(dir: &Path) -> Self {
        Cmd {
            dir: dir.to_path_buf(),
            args: Vec::new(),
            trailing: Vec::new(),
            env: Vec::new(),
        }
    }

    /// `correct --backend B --camera C --calib K --tilt T`: one frame levelled with one reading
    /// (the test adds `--input` and `--output`, see [`Cmd::io`]).
    pub fn correct(
        dir: &Path,
        backend: &str,
        camera: impl AsRef<OsStr>,
        calib: impl AsRef<OsStr>,
        tilt: &str,
    ) -> Self {
        Cmd::new(dir)
            .arg("correct")
            .flag("--backend", backend)
            .flag("--camera", camera)
            .flag("--calib", calib)
            .flag("--tilt", tilt)
    }

    /// `warp --backend B --homography H` (the test adds `--input` and `--output`, and `--size`).
    pub fn warp(dir: &Path, backend: &str, homography: impl AsRef<OsStr>) -> Self {
        Cmd::new(dir)
            .arg("warp")
            .flag("--backend", backend)
            .flag("--homography", homography)
    }

    /// `calibrate --camera C --observations O` (the test adds `--output`).
    pub fn calibrate(
        dir: &Path,
        camera: impl AsRef<OsStr>,
        observations: impl AsRef<OsStr>,
    ) -> Self {
        Cmd::new(dir)
            .arg("calibrate")
            .flag("--camera", camera)
            .flag("--observations", observations)
    }

    /// `detect --backend cpu --camera C ... IMAGE...`: the images stay last whatever is added after.
    pub fn detect<I, S>(dir: &Path, camera: impl AsRef<OsStr>, images: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        Cmd::new(dir)
            .arg("detect")
            .flag("--backend", "cpu")
            .flag("--camera", camera)
            .trailing(images)
    }

    /// `SUBCOMMAND --backend cpu --camera C --images I... --readings R`: the commands that detect
    /// plumb lines in images with readings (`calibrate`, `evaluate`, `compare`).
    pub fn on_images<I, S>(
        dir: &Path,
        subcommand: &str,
        camera: impl AsRef<OsStr>,
        images: I,
        readings: impl AsRef<OsStr>,
    ) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        Cmd::new(dir)
            .arg(subcommand)
            .flag("--backend", "cpu")
            .flag("--camera", camera)
            .arg("--images")
            .args(images)
            .flag("--readings", readings)
    }

    /// `calibrate-camera --board B --square S --output O IMAGE...`: the images stay last.
    pub fn calibrate_camera<I, S>(
        dir: &Path,
        board: &str,
        square: &str,
        output: impl AsRef<OsStr>,
        images: I,
    ) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        Cmd::new(dir)
            .arg("calibrate-camera")
            .flag("--board", board)
            .flag("--square", square)
            .flag("--output", output)
            .trailing(images)
    }

    /// `import-camera --opencv FILE --output CAM`.
    pub fn import_camera(dir: &Path, opencv: impl AsRef<OsStr>, output: impl AsRef<OsStr>) -> Self {
        Cmd::new(dir)
            .arg("import-camera")
            .flag("--opencv", opencv)
            .flag("--output", output)
    }

    /// `import-camera FLAG FILE --output CAM`, FLAG one of `--opencv`, `--ros`, `--kalibr`.
    pub fn import_camera_as(
        dir: &Path,
        flag: &str,
        file: impl AsRef<OsStr>,
        output: impl AsRef<OsStr>,
    ) -> Self {
        Cmd::new(dir)
            .arg("import-camera")
            .flag(flag, file)
            .flag("--output", output)
    }

    /// `export-camera --camera CAM --opencv FILE`.
    pub fn export_camera(dir: &Path, camera: impl AsRef<OsStr>, opencv: impl AsRef<OsStr>) -> Self {
        Cmd::new(dir)
            .arg("export-camera")
            .flag("--camera", camera)
            .flag("--opencv", opencv)
    }

    /// One argument.
    pub fn arg(mut self, arg: impl AsRef<OsStr>) -> Self {
        self.args.push(arg.as_ref().to_os_string());
        self
    }

    /// Several arguments, in order.
    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        self.args
            .extend(args.into_iter().map(|a| a.as_ref().to_os_string()));
        self
    }

    /// A flag and its value: `.flag("--camera", &path)`.
    pub fn flag(self, name: &str, value: impl AsRef<OsStr>) -> Self {
        self.arg(name).arg(value)
    }

    /// `--input I --output O`.
    pub fn io(self, input: impl AsRef<OsStr>, output: impl AsRef<OsStr>) -> Self {
        self.flag("--input", input).flag("--output", output)
    }

    /// Arguments that go after all the others (positional lists such as images).
    pub fn trailing<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        self.trailing
            .extend(args.into_iter().map(|a| a.as_ref().to_os_string()));
        self
    }

    /// An environment variable for the run.
    pub fn env(mut self, key: impl AsRef<OsStr>, value: impl AsRef<OsStr>) -> Self {
        self.env
            .push((key.as_ref().to_os_string(), value.as_ref().to_os_string()));
        self
    }

    /// The command line, for messages.
    fn line(&self) -> String {
        let words: Vec<_> = self
            .args
            .iter()
            .chain(&self.trailing)
            .map(|a| a.to_string_lossy())
            .collect();
        format!("plumbline {}", words.join(" "))
    }

    /// The process to run, for tests that wire its standard streams themselves.
    pub fn command(&self) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_plumbline"));
        c.args(&self.args)
            .args(&self.trailing)
            .envs(self.env.iter().map(|(k, v)| (k, v)))
            .current_dir(&self.dir);
        c
    }

    /// Runs it, whatever the outcome.
    pub fn run(&self) -> Output {
        self.command()
            .output()
            .unwrap_or_else(|e| panic!("{}: {e}", self.line()))
    }

    /// Runs it, killing it and failing the test if it is still running after `limit` (a run that
    /// stalls); returns its output and how long it took.
    pub fn run_within(&self, limit: Duration) -> (Output, Duration) {
        let start = Instant::now();
        let mut child = self
            .command()
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{}: {e}", self.line()));
        // Both pipes are read as the run goes, so that it never waits on a full one.
        fn drain(pipe: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<Vec<u8>> {
            std::thread::spawn(move || {
                let mut bytes = Vec::new();
                if let Some(mut p) = pipe {
                    let _ = p.read_to_end(&mut bytes);
                }
                bytes
            })
        }
        let (stdout, stderr) = (drain(child.stdout.take()), drain(child.stderr.take()));
        let status = loop {
            if let Some(status) = child.try_wait().expect("wait") {
                break status;
            }
            if start.elapsed() > limit {
                let _ = child.kill();
                let _ = child.wait();
                panic!("{}: still running after {limit:?}", self.line());
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let elapsed = start.elapsed();
        let output = Output {
            status,
            stdout: stdout.join().expect("stdout"),
            stderr: stderr.join().expect("stderr"),
        };
        (output, elapsed)
    }

    /// Runs it and asserts it succeeded, showing its stderr otherwise.
    pub fn ok(&self) -> Output {
        let out = self.run();
        assert!(
            out.status.success(),
            "{}: exit {:?}: {}",
            self.line(),
            out.status.code(),
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }

    /// Runs it and asserts it failed cleanly (see [`assert_clean_failure`]); returns the error line.
    pub fn fails(&self, needles: &[&str]) -> String {
        assert_clean_failure(&self.run(), needles)
    }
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

/// A PNG chunk: length, type, data, CRC.
pub fn png_chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in bytes {
            crc ^= b as u32;
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
    out
}
