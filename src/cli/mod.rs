//! The command-line tool's rooms: one module per command (each one `run` function), the argument
//! groups several commands share (flattened into them with `#[command(flatten)]`), and the few
//! helpers every command uses: the fallback note, the progress bar, flag names for library settings.
//!
//! The library speaks of values ("minimum line length must be > 0, got -5"); [`flag_for_setting`]
//! names the flag that set the value, so the tool can say `--min-length: ...`.

pub(crate) mod calibrate;
pub(crate) mod camera;
pub(crate) mod correct;
pub(crate) mod demo;
pub(crate) mod detect;
pub(crate) mod devices;
pub(crate) mod practical;
pub(crate) mod simulate;

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use plumbline::detect::DetectOptions;
use plumbline::geometry::inclinometer::parse_scale;
use plumbline::{io, BackendChoice};

/// `--backend`: which engine runs the kernels.
#[derive(clap::Args, Debug, Clone, Copy)]
pub(crate) struct BackendArgs {
    /// gpu, cpu or auto (a hardware GPU when one opens, else the CPU: a software adapter such as
    /// lavapipe is passed over unless WGPU_ADAPTER_NAME names it; no adapter at all is noted on stderr).
    #[arg(long, default_value = "auto")]
    pub(crate) backend: BackendChoice,
}

impl BackendArgs {
    /// Opens the chosen backend through the library's one door, noting a fallback on stderr (not
    /// a software adapter passed over: the CPU twins are the faster engine there).
    pub(crate) fn open(&self) -> Result<plumbline::Backend> {
        let opened = plumbline::Backend::open(self.backend)?;
        if !opened.software_adapter {
            note_fallback(opened.fallback.as_deref());
        }
        Ok(opened.backend)
    }
}

/// `--camera`: the camera file.
#[derive(clap::Args, Debug, Clone)]
pub(crate) struct CameraArgs {
    /// Camera file (JSON: width, height, fx, fy, cx, cy, distortion).
    #[arg(long, value_name = "CAM")]
    pub(crate) camera: PathBuf,
}

impl CameraArgs {
    /// Reads the camera file.
    pub(crate) fn read(&self) -> Result<plumbline::geometry::Camera> {
        Ok(io::read_camera(&self.camera)?)
    }
}

/// `--readings` with `--counts-scale`: the inclinometer readings of a set of images.
#[derive(clap::Args, Debug, Clone)]
pub(crate) struct ReadingsArgs {
    /// Readings CSV (image,theta,phi; `correct` also reads t,theta,phi, for a video or with --fps).
    #[arg(long, value_name = "CSV")]
    pub(crate) readings: Option<PathBuf>,
    /// Readings are raw signed counts with this scale in degrees per count (e.g. 1/3600).
    #[arg(long, value_name = "SCALE", allow_hyphen_values = true)]
    pub(crate) counts_scale: Option<String>,
}

impl ReadingsArgs {
    /// Reads the CSV at `csv` with the counts scale, if any.
    pub(crate) fn read(&self, csv: &std::path::Path) -> Result<Vec<io::ReadingRow>> {
        Ok(io::read_readings(csv, &self.options()?)?)
    }

    /// Reads the CSV at `csv`, by image name or by time (`t`).
    pub(crate) fn read_any(&self, csv: &std::path::Path) -> Result<io::Readings> {
        Ok(io::read_readings_file(csv, &self.options()?)?)
    }

    fn options(&self) -> Result<io::ReadingsOptions> {
        Ok(io::ReadingsOptions {
            degrees_per_count: self
                .counts_scale
                .as_deref()
                .map(|t| parse_scale(t).with_context(|| "--counts-scale"))
                .transpose()?,
        })
    }
}

/// `--min-length` and the frame budget: the detection settings a user may change.
#[derive(clap::Args, Debug, Clone, Copy)]
pub(crate) struct DetectArgs {
    /// Shortest plumb line kept, pixels (the paper's D; default 60, less on frames whose shorter
    /// side is under 768 px: 30 at 512 x 384, never under 16).
    #[arg(long, value_name = "PX", allow_hyphen_values = true)]
    pub(crate) min_length: Option<f64>,
    #[command(flatten)]
    pub(crate) read: ReadArgs,
}

impl DetectArgs {
    /// The detection settings for `camera`'s frames: the library's defaults for their size
    /// ([`DetectOptions::for_frame`]) with the given minimum length and budget.
    pub(crate) fn options(&self, camera: &plumbline::geometry::Camera) -> Result<DetectOptions> {
        let mut o = DetectOptions {
            max_pixels: self.read.max_pixels()?,
            ..DetectOptions::for_frame(camera.width, camera.height)
        };
        if let Some(m) = self.min_length {
            o.min_length_px = m;
        }
        Ok(o)
    }
}

/// `--strip-metadata`: what a still output carries over from its input.
#[derive(clap::Args, Debug, Clone, Copy)]
pub(crate) struct WriteArgs {
    /// Write the output's pixels only, without the ICC colour profile and EXIF block (time, camera,
    /// GPS, ...) it carries over from its input by default.
    #[arg(long)]
    pub(crate) strip_metadata: bool,
}

impl WriteArgs {
    /// The metadata an output of `input` carries: none with `--strip-metadata`; `upright` for a
    /// levelled frame, whose EXIF orientation is written as 1.
    pub(crate) fn metadata(
        &self,
        input: &std::path::Path,
        upright: bool,
    ) -> Result<plumbline::image::Metadata> {
        if self.strip_metadata {
            return Ok(plumbline::image::Metadata::default());
        }
        let read = plumbline::image::read_metadata(input)?;
        Ok(plumbline::image::Metadata { upright, ..read })
    }
}

/// `--max-megapixels`: the decoding budget of every frame read from a file.
#[derive(clap::Args, Debug, Clone, Copy)]
pub(crate) struct ReadArgs {
    /// Largest frame accepted, megapixels: a file whose header claims more is refused before it is
    /// decoded.
    #[arg(long, value_name = "MP", default_value_t = plumbline::image::DEFAULT_MAX_MEGAPIXELS as f64, allow_hyphen_values = true)]
    pub(crate) max_megapixels: f64,
}

impl ReadArgs {
    /// The budget in pixels.
    pub(crate) fn max_pixels(&self) -> Result<u64> {
        let mp = self.max_megapixels;
        if !(mp.is_finite() && mp > 0.0) {
            anyhow::bail!("--max-megapixels: the frame budget must be > 0 megapixels, got {mp}");
        }
        Ok((mp * 1e6).min(u64::MAX as f64) as u64)
    }

    /// Reading options for frames of `expected` size (or any size).
    pub(crate) fn options(
        &self,
        expected: Option<(u32, u32)>,
    ) -> Result<plumbline::image::ReadOptions> {
        Ok(plumbline::image::ReadOptions {
            max_pixels: self.max_pixels()?,
            expected_size: expected,
        })
    }
}

/// The flag that sets a library setting (`plumbline::Error::Setting`'s field), where there is one.
pub(crate) fn flag_for_setting(field: &str) -> Option<&'static str> {
    Some(match field {
        "min_length_px" => "--min-length",
        "backend" => "--backend",
        "groups" => "--groups",
        "images_per_group" => "--images",
        "repetitions" => "--repetitions",
        "noise_px" => "--noise-px",
        "square" => "--square",
        "model" => "--model",
        "board" => "--board",
        "alpha" => "--alpha",
        "max_pixels" => "--max-megapixels",
        "size" => "--size",
        "fps" => "--fps",
        "canvas" => "--fit/--crop",
        _ => return None,
    })
}

/// Set by the signal handler when it starts stopping the run.
static STOPPING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether a signal's handler is stopping the run: a command that failed meanwhile (its `ffmpeg`
/// killed) leaves the exit, and its status, to the handler.
pub(crate) fn stopping_on_signal() -> bool {
    STOPPING.load(std::sync::atomic::Ordering::SeqCst)
}

/// On SIGINT, SIGTERM or SIGHUP: stops the run's `ffmpeg` processes, waits for a group of renames in
/// progress (a frame and its sidecar), removes this run's temporary files and exits with 128 + the
/// signal, as a shell reports it.
pub(crate) fn remove_temporaries_on_signals() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        return; // without the handler a stopped run leaves temporaries; the next run sweeps them
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            STOPPING.store(true, std::sync::atomic::Ordering::SeqCst);
            // The run's ffmpeg processes first: an encoder left running would recreate its
            // temporary after it was removed.
            plumbline::video::stop_running();
            io::remove_pending_temporaries();
            std::process::exit(128 + sig);
        }
    });
}

/// `e`, where it refuses data for want of lines (degenerate), with a hint naming `--min-length`
/// when only lines of `min_length` px or more were looked for: lines the data lacked may be
/// shorter (small frames), so the hint offers half that length.
pub(crate) fn with_min_length_hint(e: plumbline::Error, min_length: f64) -> anyhow::Error {
    let shorter = (0.5 * min_length).max(plumbline::detect::MIN_MIN_LENGTH_PX);
    match &e {
        plumbline::Error::Degenerate(m) if !m.contains("line length") && shorter < min_length => {
            anyhow::anyhow!(
                "{e}; only lines of {min_length} px or more were looked for: on small frames, \
                 shorter ones may help (--min-length {shorter})"
            )
        }
        _ => anyhow::Error::new(e),
    }
}

/// Says once on stderr that `auto` fell back to the CPU.
pub(crate) fn note_fallback(reason: Option<&str>) {
    if let Some(r) = reason {
        let _ = writeln!(std::io::stderr(), "plumbline: {r}; using the CPU backend");
    }
}

/// Notes on stderr the frames `auto` levelled on the CPU because the GPU could not hold them.
pub(crate) fn note_cpu_frames(frames: u64) {
    if frames > 0 {
        let _ = writeln!(
            std::io::stderr(),
            "plumbline: {frames} frame(s) over the GPU's limits (a binding or texture too small for \
             one output row); levelled on the CPU backend"
        );
    }
}

/// A progress bar on stderr when it is a terminal.
/// Progress of a stream whose length is not known ahead (a video): frames done and the rate.
pub(crate) fn progress_open(stage: &str, unit: &str, done: usize, start: Instant) {
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return;
    }
    let rate = done as f64 / start.elapsed().as_secs_f64().max(1e-9);
    let _ = write!(
        std::io::stderr(),
        "\r{stage}: {done} {unit}, {rate:.1} {unit}/s"
    );
}

pub(crate) fn progress(stage: &str, unit: &str, done: usize, total: usize, start: Instant) {
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return;
    }
    let width = 30;
    let filled = done * width / total.max(1);
    let rate = done as f64 / start.elapsed().as_secs_f64().max(1e-9);
    let _ = write!(
        std::io::stderr(),
        "\r{stage} [{}{}] {done}/{total} {unit}, {rate:.1} {unit}/s",
        "=".repeat(filled),
        " ".repeat(width - filled)
    );
    if done == total {
        let _ = writeln!(std::io::stderr());
    }
}

/// Parses `WxH` (also `COLSxROWS`) into two positive whole numbers; `flag` names the flag in errors.
pub(crate) fn parse_size(flag: &str, text: &str) -> Result<(u32, u32)> {
    let bad = || {
        let example = if flag == "--board" {
            "COLSxROWS inner corners with positive whole numbers, e.g. 9x6"
        } else {
            "WxH with positive whole numbers, e.g. 4090x3072"
        };
        anyhow::anyhow!(
            "{flag} {}: expected {example}",
            plumbline::error::quoted(text)
        )
    };
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok((w, h))
}

/// Refuses, before any work, two images of one file name (`a/view01.jpg`, `b/view01.jpg`, or one
/// image given twice): readings, observations and camera files name views by file name, so the two
/// would be one view (`detect`, `calibrate --images`, `calibrate-camera`).
pub(crate) fn check_names_distinct(files: &[PathBuf]) -> Result<()> {
    let mut names = std::collections::HashMap::new();
    for f in files {
        if let Some(other) = names.insert(io::file_name_of(f), f) {
            anyhow::bail!(
                "{} and {}: two images of one name (or one image twice); views are named by file \
                 name (in readings, observations and camera files), so give each image its own name",
                other.display(),
                f.display()
            );
        }
    }
    check_files_distinct(files)
}

/// Refuses one photo given twice under two names (a link, a hard link or a copy): counted as two
/// views it weighs twice in a fit and shrinks the fit's reported uncertainty while biasing it.
/// Files are compared by identity (device and inode, through links), then byte for byte among
/// those of one size.
fn check_files_distinct(files: &[PathBuf]) -> Result<()> {
    let mut by_id = std::collections::HashMap::new();
    let mut by_size: std::collections::HashMap<u64, Vec<&PathBuf>> =
        std::collections::HashMap::new();
    let twice = |a: &PathBuf, b: &PathBuf, how: &str| {
        anyhow::anyhow!(
            "{} and {}: one photo given twice ({how}); as two views it would weigh twice in the \
             fit: give each photo once",
            a.display(),
            b.display()
        )
    };
    for f in files {
        // Unreadable files are left to the reader, which names them.
        let (Ok(m), Some(id)) = (std::fs::metadata(f), io::file_id(f)) else {
            continue;
        };
        if let Some(other) = by_id.insert(id, f) {
            return Err(twice(other, f, "one file, through a link"));
        }
        by_size.entry(m.len()).or_default().push(f);
    }
    for same_size in by_size.values().filter(|v| v.len() > 1) {
        // The ends first (a frame stream's files are all of one size): only files whose ends
        // agree are compared whole.
        let mut seen: Vec<(&PathBuf, Vec<u8>)> = Vec::new();
        for f in same_size {
            let Ok(ends) = file_ends(f) else {
                continue;
            };
            for (other, _) in seen.iter().filter(|(_, e)| *e == ends) {
                if same_bytes(other, f).unwrap_or(false) {
                    return Err(twice(other, f, "the same bytes"));
                }
            }
            seen.push((f, ends));
        }
    }
    Ok(())
}

/// Bytes read from each end of a file to tell files of one size apart.
const END_BYTES: u64 = 64 * 1024;

/// The first and last [`END_BYTES`] of a file.
fn file_ends(path: &std::path::Path) -> std::io::Result<Vec<u8>> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    let mut out = Vec::new();
    (&mut f).take(END_BYTES).read_to_end(&mut out)?;
    if len > END_BYTES {
        f.seek(SeekFrom::Start(
            len.saturating_sub(END_BYTES).max(END_BYTES),
        ))?;
        f.take(END_BYTES).read_to_end(&mut out)?;
    }
    Ok(out)
}

/// Whether two files hold the same bytes, read a block at a time.
fn same_bytes(a: &std::path::Path, b: &std::path::Path) -> std::io::Result<bool> {
    use std::io::Read;
    let (mut x, mut y) = (std::fs::File::open(a)?, std::fs::File::open(b)?);
    let (mut bx, mut by) = (vec![0u8; 1 << 20], vec![0u8; 1 << 20]);
    loop {
        let n = x.read(&mut bx)?;
        if n == 0 {
            return Ok(y.read(&mut by[..1])? == 0);
        }
        y.read_exact(&mut by[..n])?;
        if bx[..n] != by[..n] {
            return Ok(false);
        }
    }
}

/// [`io::check_output_kinds`] of the outputs given: file outputs and folder outputs, as
/// [`guard`] takes its paths (`None`s, flags not given, skipped).
pub(crate) fn check_kinds(
    files: &[Option<&std::path::Path>],
    folders: &[Option<&std::path::Path>],
) -> Result<()> {
    let (files, folders): (Vec<&std::path::Path>, Vec<&std::path::Path>) = (
        files.iter().flatten().copied().collect(),
        folders.iter().flatten().copied().collect(),
    );
    Ok(io::check_output_kinds(&files, &folders)?)
}

/// The output policy, before any work: no output may be, hold or lie inside an input
/// ([`io::check_outputs`]). `None`s (flags not given) are skipped.
pub(crate) fn guard(
    inputs: &[Option<&std::path::Path>],
    many: &[PathBuf],
    outputs: &[Option<&std::path::Path>],
) -> Result<()> {
    let mut ins: Vec<&std::path::Path> = inputs.iter().flatten().copied().collect();
    ins.extend(many.iter().map(PathBuf::as_path));
    let outs: Vec<&std::path::Path> = outputs.iter().flatten().copied().collect();
    Ok(io::check_outputs(&ins, &outs)?)
}

/// The most characters of an error line: what the library did not shorten itself (a long path
/// repeated, a long list) is cut in the middle, keeping its start (the file, the field) and its end
/// (the reason, the advice).
const MAX_ERROR_CHARS: usize = 4000;

/// `text` cut to [`MAX_ERROR_CHARS`] (see there).
pub(crate) fn within_line(text: String) -> String {
    let n = text.chars().count();
    if n <= MAX_ERROR_CHARS {
        return text;
    }
    let keep = MAX_ERROR_CHARS / 2;
    let head: String = text.chars().take(keep).collect();
    let tail: String = text.chars().skip(n - keep).collect();
    format!(
        "{head} ... ({} characters left out) ... {tail}",
        n - 2 * keep
    )
}
