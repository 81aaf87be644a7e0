//! `plumbline correct` (one frame, or a folder with readings) and `plumbline warp` (a homography
//! file applied to one image).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use plumbline::correct::{
    correct_batch, correct_video, BatchOptions, BatchReadings, Corrector, CorrectorOptions,
    FrameRecord,
};
use plumbline::geometry::{parse_angle_deg, Reading};
use plumbline::image::{check_output_type, format_for_path, read_image_with, write_image_with};
use plumbline::io;
use plumbline::video::is_video;
use plumbline::warp::canvas::Canvas;
use plumbline::warp::{WarpMap, Warper};

use super::{
    guard, parse_size, progress, progress_open, BackendArgs, CameraArgs, ReadArgs, ReadingsArgs,
    WriteArgs,
};

/// Level tilted frames: undistortion and the levelling homography in one resampling pass.
#[derive(clap::Args, Debug)]
pub(crate) struct CorrectArgs {
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    camera: CameraArgs,
    /// Calibration file (from `plumbline calibrate`, or any JSON with an "R_ic" key).
    #[arg(long, value_name = "CALIB")]
    calib: PathBuf,
    /// Inclinometer reading of a single frame: THETA,PHI in degrees (decimal or DMS).
    #[arg(
        long,
        value_name = "THETA,PHI",
        allow_hyphen_values = true,
        conflicts_with = "readings"
    )]
    tilt: Option<String>,
    #[command(flatten)]
    readings: ReadingsArgs,
    #[command(flatten)]
    read: ReadArgs,
    #[command(flatten)]
    write: WriteArgs,
    /// Input image, or folder with --readings.
    #[arg(long, value_name = "IMG|DIR")]
    input: PathBuf,
    /// Output image, or folder with --readings.
    #[arg(long, value_name = "IMG|DIR")]
    output: PathBuf,
    /// Write the homography used (undistorted input pixel -> output pixel), single frame only.
    #[arg(long, value_name = "H", conflicts_with = "readings")]
    homography_out: Option<PathBuf>,
    /// Canvas holding the whole corrected frame.
    #[arg(long, conflicts_with = "crop")]
    fit: bool,
    /// Largest rectangle with no empty pixels.
    #[arg(long)]
    crop: bool,
    /// Heading rotation alpha in degrees, decimal or DMS (default: keep the camera's heading).
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    alpha: Option<String>,
    /// Per-frame report: one JSON object per frame, a line each, as it is written (batch only).
    #[arg(long, value_name = "FILE.jsonl", requires = "readings")]
    report: Option<PathBuf>,
    /// Mount-drift watch: measure each levelled frame's own vertical against the reading's
    /// (`drift_deg` and its `drift_sigma_deg` in the report) and name the frames over DEG degrees
    /// by more than two standard deviations.
    #[arg(
        long,
        value_name = "DEG",
        requires = "readings",
        allow_hyphen_values = true
    )]
    check_drift: Option<f64>,
    /// Level a frame that has no reading from its own vertical vanishing point (`vp`; marked in the
    /// report); a frame with too few lines is still refused.
    #[arg(long, value_name = "vp", value_parser = ["vp"], requires = "readings")]
    fallback: Option<String>,
    /// Frame rate of a folder of stills whose readings are timed (`t`): frame i (in name order) is at
    /// i / FPS seconds (a number, or a fraction as ffmpeg writes rates: 30000/1001).
    #[arg(
        long,
        value_name = "FPS",
        requires = "readings",
        allow_hyphen_values = true
    )]
    fps: Option<String>,
    /// Leave frames whose output and homography sidecar already exist (outputs are written whole
    /// or not at all, so an interrupted batch resumes).
    #[arg(long, requires = "readings")]
    skip_existing: bool,
}

/// Runs `correct`.
pub(crate) fn run_correct(a: CorrectArgs, out: &mut dyn Write) -> Result<()> {
    guard(
        &[
            Some(&a.camera.camera),
            Some(&a.calib),
            Some(&a.input),
            a.readings.readings.as_deref(),
        ],
        &[],
        &[
            Some(&a.output),
            a.homography_out.as_deref(),
            a.report.as_deref(),
        ],
    )?;
    let alpha = a
        .alpha
        .as_deref()
        .map(parse_alpha)
        .transpose()?
        .map(f64::to_radians);
    let cam = a.camera.read()?;
    let cal = io::read_calibration(&a.calib)?;
    let canvas = if a.fit {
        Canvas::Fit
    } else if a.crop {
        Canvas::Crop
    } else {
        Canvas::Same
    };
    let options = CorrectorOptions {
        backend: a.backend.backend,
        canvas,
        alpha,
        max_pixels: a.read.max_pixels()?,
    };
    match (&a.tilt, &a.readings.readings) {
        (Some(tilt), None) => {
            // The batch's flags mean nothing for one frame: refused, not ignored.
            let batch_only = [
                ("--report", a.report.is_some()),
                ("--skip-existing", a.skip_existing),
                ("--fps", a.fps.is_some()),
                ("--check-drift", a.check_drift.is_some()),
                ("--fallback", a.fallback.is_some()),
                ("--counts-scale", a.readings.counts_scale.is_some()),
            ];
            if let Some((flag, _)) = batch_only.iter().find(|(_, given)| *given) {
                bail!(
                    "{flag} applies to a batch (--readings CSV over a folder or a video), not to one \
                     frame levelled with --tilt"
                );
            }
            if a.input.is_dir() {
                bail!(
                    "--input: {}: is a folder; a folder is levelled with --readings CSV, --tilt \
                     levels one image",
                    a.input.display()
                );
            }
            let reading = parse_tilt(tilt)?;
            // A video given with --tilt: said so, not "not a recognised image" (the content
            // decides: a JPEG named .mp4 is one image).
            if is_video(&a.input) && !starts_as_image(&a.input) {
                bail!(
                    "--input: {}: is a video; --tilt levels one image: a video's frames take \
                     their readings by time (--readings CSV with a `t` column)",
                    a.input.display()
                );
            }
            format_for_path(&a.output)?;
            super::check_kinds(&[Some(&a.output), a.homography_out.as_deref()], &[])?;
            let size = Some((cam.width, cam.height));
            let frame = read_image_with(&a.input, &a.read.options(size)?)?;
            check_output_type(&a.output, frame.format)?;
            let mut corrector = Corrector::on(cam, cal.r_ic, options, &a.backend.open()?)?;
            let metadata = a.write.metadata(&a.input, true)?;
            let (img, h) = corrector
                .correct(&frame, &reading)
                .with_context(|| a.input.display().to_string())?;
            super::note_cpu_frames(corrector.cpu_frames());
            // The frame and its homography appear together or not at all (a full disk, a signal
            // between them).
            let encoded = plumbline::image::encode_file_with(&img, &a.output, &metadata)?;
            let json = io::homography_json(&h);
            let json = [json.as_slice()];
            let json = io::Runs(&json);
            let mut files: Vec<(&std::path::Path, &dyn io::Contents)> =
                vec![(a.output.as_path(), &encoded)];
            files.extend(
                a.homography_out
                    .as_deref()
                    .map(|hp| (hp, &json as &dyn io::Contents)),
            );
            Ok(io::write_atomic_contents(&files)?)
        }
        (None, Some(csv)) => run_batch(&a, csv, cam, cal.r_ic, options, out),
        _ => {
            bail!("correct needs either --tilt THETA,PHI (one frame) or --readings CSV (a folder)")
        }
    }
}

/// Whether a batch's `--input` is a video rather than a folder of stills: a file with a video's
/// name, or any other file that is not an image where the readings are timed (`ffprobe` then
/// decides what it holds: a camcorder's `.MTS`, a `.3gp`...). A file given with readings by image
/// name is listed as the folder they call for, and the listing's error says it is none.
fn input_is_video(input: &std::path::Path, readings: &io::Readings) -> Result<bool> {
    let meta = std::fs::metadata(input)
        .map_err(|e| anyhow::anyhow!("--input: {}: {e}", input.display()))?;
    if meta.is_dir() {
        return Ok(false);
    }
    // The content decides where there is one to read (a FIFO is not opened: it would block): a
    // JPEG named `.mp4` is one image, an MP4 named `.jpg` a video.
    let head = if meta.is_file() {
        file_head(input).map_err(|e| anyhow::anyhow!("--input: {}: {e}", input.display()))?
    } else {
        Vec::new()
    };
    let named_image = plumbline::correct::is_image_name(input);
    if plumbline::image::is_still_image(&head) || (named_image && head.is_empty()) {
        bail!(
            "--input: {}: is one image: level it with --tilt THETA,PHI (--readings takes a folder \
             of images or a video)",
            input.display()
        );
    }
    Ok(is_video(input) || named_image || matches!(readings, io::Readings::ByTime(_)))
}

/// Notes on stderr the readings that name no frame of the folder `input` (a frame missing or
/// renamed would otherwise go unmentioned), a few by name.
pub(crate) fn note_unmatched(unmatched: &[String], input: &std::path::Path) {
    if unmatched.is_empty() {
        return;
    }
    let named: Vec<String> = unmatched
        .iter()
        .take(UNMATCHED_NAMED)
        .map(|n| {
            if n.starts_with('.') {
                format!("{n} (a hidden name: not a frame)")
            } else if input.join(n).is_file() {
                format!(
                    "{n} (not an image's name: a batch reads {})",
                    plumbline::correct::IMAGE_EXTENSIONS.join(", ")
                )
            } else {
                n.clone()
            }
        })
        .collect();
    let more = match unmatched.len() > UNMATCHED_NAMED {
        true => format!(" and {} more", unmatched.len() - UNMATCHED_NAMED),
        false => String::new(),
    };
    let _ = writeln!(
        std::io::stderr(),
        "note: {} reading(s) name no frame of {}: {}{more}",
        unmatched.len(),
        input.display(),
        named.join(", ")
    );
}

/// Readings without a frame named in the note, at most.
const UNMATCHED_NAMED: usize = 5;

/// The batch flags' values, and those a video cannot take: a video is written whole or not at
/// all, so there is no half-done one to resume, and its frames carry their own times.
fn check_batch_flags(a: &CorrectArgs, video: bool) -> Result<()> {
    if video && a.skip_existing {
        bail!("--skip-existing: a video is written whole or not at all, so there is nothing to resume; leave it out");
    }
    if video && a.write.strip_metadata {
        bail!(
            "--strip-metadata applies to still outputs; a levelled video keeps its streams' tags"
        );
    }
    if !video && !a.output.exists() && plumbline::correct::is_image_name(&a.output) {
        bail!(
            "--output {}: a batch writes a folder of levelled frames, and this is an image's name; \
             give a folder",
            a.output.display()
        );
    }
    if video && a.fps.is_some() {
        bail!("--fps: a video's frames carry their own times (ffprobe's); leave it out");
    }
    if let Some(fps) = a.fps.as_deref().map(parse_rate).transpose()? {
        if !(fps.is_finite() && fps > 0.0) {
            bail!("--fps: the frame rate must be a finite number > 0, got {fps}");
        }
    }
    if let Some(d) = a.check_drift {
        if !(d.is_finite() && d >= 0.0) {
            bail!(
                "--check-drift: the drift limit must be a finite number of degrees >= 0, got {d}"
            );
        }
    }
    Ok(())
}

/// `correct --readings CSV`: a folder of stills or a video, pipelined.
fn run_batch(
    a: &CorrectArgs,
    csv: &std::path::Path,
    cam: plumbline::geometry::Camera,
    r_ic: nalgebra::Matrix3<f64>,
    options: CorrectorOptions,
    out: &mut dyn Write,
) -> Result<()> {
    let readings = a.readings.read_any(csv)?;
    let video = input_is_video(&a.input, &readings)?;
    let mut corrector = Corrector::on(cam, r_ic, options, &a.backend.open()?)?;
    let start = std::time::Instant::now();
    if let Some(report) = &a.report {
        plumbline::correct::check_batch_side_output(&a.input, &a.output, report)
            .context("--report")?;
    }
    check_batch_flags(a, video)?;
    // A video is written as one file, a folder's frames into a folder.
    let output = Some(a.output.as_path());
    let (files, folders) = if video {
        ([output], [None])
    } else {
        ([None], [output])
    };
    super::check_kinds(&files, &folders)?;
    let batch = BatchOptions {
        skip_existing: a.skip_existing,
        check_drift: a.check_drift.is_some(),
        fallback_vp: a.fallback.is_some(),
        strip_metadata: a.write.strip_metadata,
        ..BatchOptions::default()
    };
    // Opened only now, every argument checked, so a refused run leaves an earlier report alone:
    // a video's report is staged beside it and committed with the video; a folder's goes on
    // after the lines of the frames already done when resuming (--skip-existing).
    let mut log = match &a.report {
        Some(p) if video => Some(FrameLog::staged(p)?),
        Some(p) => Some(FrameLog::streamed(p, a.skip_existing)),
        None => None,
    };
    let mut watch = DriftTally::default();
    let limit = a.check_drift;
    let mut record = |r: &FrameRecord| {
        if r.source == "vp" {
            watch.vp += 1;
        }
        if let Some(limit) = limit {
            watch.count(r, limit);
        }
        match log.as_mut() {
            Some(l) => l.write(r),
            None => Ok(()),
        }
    };
    if video {
        let io::Readings::ByTime(timed) = &readings else {
            bail!(
                "--readings: {}: a video's readings are matched by time: the file needs a \
                 `t` column (seconds from the video's start), not `image`",
                csv.display()
            );
        };
        let reading_at = |_: usize, t: f64| timed.at(t).map(|(r, s)| (r, s.as_str()));
        let done = correct_video(
            &mut corrector,
            &a.input,
            &a.output,
            &reading_at,
            &batch,
            |done| progress_open("correcting", "frames", done, start),
            &mut record,
        )?;
        super::note_cpu_frames(corrector.cpu_frames());
        if let Some(l) = log {
            l.finish()?;
        }
        for note in &done.notes {
            let _ = writeln!(std::io::stderr(), "note: {note}");
        }
        let deinterlaced = match &done.info.interlaced {
            Some(order) => format!(", deinterlaced (field order {order})"),
            None => String::new(),
        };
        writeln!(
            out,
            "corrected {} frame(s) of {}{deinterlaced} into {}{} ({})",
            done.frames,
            a.input.display(),
            a.output.display(),
            watch.summary(limit),
            corrector.engine_name()
        )?;
        return Ok(());
    }
    let by = batch_readings(&readings, a.fps.as_deref(), csv)?;
    let report = correct_batch(
        &mut corrector,
        &by,
        &a.input,
        &a.output,
        &batch,
        |done, total| progress("correcting", "frames", done, total, start),
        &mut record,
    )?;
    super::note_cpu_frames(corrector.cpu_frames());
    note_unmatched(&report.unmatched, &a.input);
    if let Some(l) = log {
        let missing = l.finish()?;
        note_skipped_without_lines(&missing, &report.skipped, a.report.as_deref());
    }
    let skipped = if a.skip_existing {
        format!(", {} skipped (already done)", report.skipped.len())
    } else {
        String::new()
    };
    writeln!(
        out,
        "corrected {} frame(s) into {}{skipped}{} ({})",
        report.written.len(),
        a.output.display(),
        watch.summary(limit),
        corrector.engine_name()
    )?;
    if let Some((first, rest)) = report.failed.split_first() {
        for f in rest {
            let _ = writeln!(std::io::stderr(), "error: {f}");
        }
        bail!(
            "{} of {} frame(s) failed; first: {first}",
            report.failed.len(),
            report.failed.len() + report.written.len(),
        );
    }
    Ok(())
}

/// The summary's drift part: how many frames exceeded the limit, and how many had too few lines.
/// Frames a drift figure puts over the limit only with their lines' uncertainty: `drift_deg` more
/// than this many standard deviations (`drift_sigma_deg`) over the limit flags a frame.
const DRIFT_SIGMAS: f64 = 2.0;

/// Frames the drift summary names by name, of each kind.
const DRIFT_NAMED: usize = 5;

/// What the mount-drift watch said of a batch's frames (`--check-drift DEG`).
#[derive(Default)]
struct DriftTally {
    /// Frames whose own vertical is significantly over the limit (named on stderr as they come).
    drifted: Vec<String>,
    /// Frames over the limit within [`DRIFT_SIGMAS`] of their lines' uncertainty.
    uncertain: Vec<String>,
    /// Frames with too few agreeing plumb lines for a figure.
    unmeasured: Vec<String>,
    /// Frames levelled from their own vertical (`--fallback vp`, no reading).
    vp: usize,
}

impl DriftTally {
    /// Counts one frame; a significant drift is named on stderr at once.
    fn count(&mut self, r: &FrameRecord, limit: f64) {
        let Some(d) = r.drift_deg else {
            if r.source != "vp" {
                self.unmeasured.push(r.frame.clone());
            }
            return;
        };
        if d <= limit {
            return;
        }
        let sigma = r.drift_sigma_deg.unwrap_or(0.0);
        if d - DRIFT_SIGMAS * sigma > limit {
            let at = r.t.map(|t| format!(" (t = {t:.3} s)")).unwrap_or_default();
            let _ = writeln!(
                std::io::stderr(),
                "drift: frame {}{at}: its own vertical is {d:.2}° ± {sigma:.2}° from the reading's \
                 (over {limit}°, {} plumb lines): the mount may have moved",
                r.frame,
                r.drift_lines.unwrap_or(0)
            );
            self.drifted.push(r.frame.clone());
        } else {
            self.uncertain.push(r.frame.clone());
        }
    }

    /// The summary's clause: frames over the limit, over it only within their uncertainty, and
    /// without a figure, the last two named (a few).
    fn summary(&self, limit: Option<f64>) -> String {
        let vp = match self.vp {
            0 => String::new(),
            n => format!(", {n} levelled from their own vertical (--fallback vp: no reading)"),
        };
        let Some(l) = limit else {
            return vp;
        };
        let named = |frames: &[String]| match frames.len() {
            0 => String::new(),
            n => {
                let shown: Vec<&str> = frames
                    .iter()
                    .take(DRIFT_NAMED)
                    .map(String::as_str)
                    .collect();
                let more = if n > DRIFT_NAMED { ", ..." } else { "" };
                format!(" ({}{more})", shown.join(", "))
            }
        };
        let uncertain = if self.uncertain.is_empty() {
            String::new()
        } else {
            format!(
                ", {} over it only within {DRIFT_SIGMAS} standard deviations of their lines' \
                 scatter{} (drift_sigma_deg in the report)",
                self.uncertain.len(),
                named(&self.uncertain)
            )
        };
        format!(
            "{vp}, {} over the {l}° drift limit{uncertain}, {} with too few lines to tell{}",
            self.drifted.len(),
            self.unmeasured.len(),
            named(&self.unmeasured)
        )
    }
}

/// The per-frame report (`--report FILE.jsonl`): a JSON object a line, each written whole and
/// flushed as its frame is written. A folder's report ([`FrameLog::streamed`]) is the file itself,
/// opened at its first line (a run refused before any frame leaves an earlier report alone), so a
/// killed run leaves whole lines for the frames it finished, which a resumed run goes on after. A
/// video's ([`FrameLog::staged`]) is a temporary beside it, committed with the video: whole or
/// absent, as the video is.
pub(crate) struct FrameLog {
    file: Option<std::io::BufWriter<std::fs::File>>,
    path: PathBuf,
    append: bool,
    staged: Option<io::Temporary>,
}

impl FrameLog {
    /// The report of a folder batch, created (or, `append`ing, opened to go on after its last
    /// line) when its first line is written.
    pub(crate) fn streamed(path: &std::path::Path, append: bool) -> Self {
        FrameLog {
            file: None,
            path: path.to_path_buf(),
            append,
            staged: None,
        }
    }

    /// The report of a video: written into a temporary beside `path`, renamed over it by
    /// [`FrameLog::finish`], removed if the run fails or is stopped.
    pub(crate) fn staged(path: &std::path::Path) -> Result<Self> {
        let tmp = io::Temporary::beside(path)
            .with_context(|| format!("{}: cannot create the report", path.display()))?;
        let file = std::fs::OpenOptions::new()
            .write(true)
            .truncate(true)
            .open(tmp.temp_path())
            .with_context(|| format!("{}: cannot create the report", path.display()))?;
        Ok(FrameLog {
            file: Some(std::io::BufWriter::new(file)),
            path: path.to_path_buf(),
            append: false,
            staged: Some(tmp),
        })
    }

    /// The open report, opening a streamed one at its first line. Appended to, a report whose
    /// last line a killed run tore gets its line ended first: the next line was glued to it, and
    /// both were lost as one line that is no JSON ([`FrameLog::finish`] drops the torn one).
    fn file(&mut self) -> plumbline::Result<&mut std::io::BufWriter<std::fs::File>> {
        let io = |e| plumbline::Error::io(&self.path, e);
        let file = match self.file.take() {
            Some(file) => file,
            None => {
                let mut file = std::fs::OpenOptions::new()
                    .read(true)
                    .write(true)
                    .create(true)
                    .append(self.append)
                    .truncate(!self.append)
                    .open(&self.path)
                    .map_err(io)?;
                if self.append && !ends_with_newline(&mut file).map_err(io)? {
                    file.write_all(b"\n").map_err(io)?;
                }
                std::io::BufWriter::new(file)
            }
        };
        Ok(self.file.insert(file))
    }

    /// Ends the run's report: a streamed one that got no line is still made (this run's report
    /// is empty, not an earlier run's); a staged one is renamed over the report. A resumed
    /// folder's report (appended to) is put in order whole: a frame redone (its output removed
    /// after an earlier run) had its line twice, and a torn line stayed; each frame now keeps its
    /// last line, the frames in name order (`correct::natural_order`), and lines that are no
    /// JSON object are dropped, the file replaced whole (a temporary renamed over it). Returns the
    /// frames the resumed report has a line for (empty for a report not appended to).
    pub(crate) fn finish(mut self) -> Result<std::collections::HashSet<String>> {
        let path = self.path.clone();
        let failed = |e| plumbline::Error::io(&path, e);
        self.file()?.flush().map_err(failed)?;
        drop(self.file.take());
        if let Some(tmp) = self.staged.take() {
            tmp.commit()?;
        }
        let mut framed = std::collections::HashSet::new();
        if self.append {
            let text = std::fs::read_to_string(&path).map_err(failed)?;
            let (tidy, frames) = tidy_report(&text);
            if tidy != text {
                io::write_atomic(&path, tidy.as_bytes())?;
            }
            framed = frames;
        }
        Ok(framed)
    }

    pub(crate) fn write(&mut self, r: &FrameRecord) -> plumbline::Result<()> {
        let frame = match r.frame.parse::<u64>() {
            Ok(i) if r.t.is_some() => serde_json::json!(i),
            _ => serde_json::json!(r.frame),
        };
        let h: Vec<Vec<f64>> = (0..3)
            .map(|i| (0..3).map(|j| r.h[(i, j)]).collect())
            .collect();
        let line = serde_json::json!({
            "frame": frame,
            "t": r.t,
            "theta_deg": r.reading.map(|x| x.theta_deg),
            "phi_deg": r.reading.map(|x| x.phi_deg),
            "source": r.source,
            "H": h,
            "valid_fraction": r.valid_fraction,
            "ms": r.ms,
            "drift_deg": r.drift_deg,
            "drift_sigma_deg": r.drift_sigma_deg,
            "drift_lines": r.drift_lines,
        });
        let path = self.path.clone();
        let io = |e| plumbline::Error::io(&path, e);
        let file = self.file()?;
        writeln!(file, "{line}").map_err(io)?;
        file.flush().map_err(io)
    }
}

/// Whether `file` is empty or its last byte ends a line.
fn ends_with_newline(file: &mut std::fs::File) -> std::io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    if file.metadata()?.len() == 0 {
        return Ok(true);
    }
    file.seek(SeekFrom::End(-1))?;
    let mut last = [0u8; 1];
    file.read_exact(&mut last)?;
    Ok(last[0] == b'\n')
}

/// A resumed report's frames skipped as done that have no line in it (the run that made them
/// wrote no report): named on stderr, so the report is not taken for the whole batch.
fn note_skipped_without_lines(
    framed: &std::collections::HashSet<String>,
    skipped: &[String],
    report: Option<&std::path::Path>,
) {
    let (Some(report), false) = (report, skipped.is_empty()) else {
        return;
    };
    let missing: Vec<&String> = skipped.iter().filter(|f| !framed.contains(*f)).collect();
    if let Some(first) = missing.first() {
        let _ = writeln!(
            std::io::stderr(),
            "note: {}: {} frame(s) skipped as already done have no line in it (an earlier run \
             wrote none for them, or lost it), first {first}",
            report.display(),
            missing.len()
        );
    }
}

/// A folder batch's report put in order ([`FrameLog::finish`]): the last line of each frame, in
/// the frames' name order; lines that are no JSON object with a `frame` are dropped. Also returns
/// the frames it has a line for (a file name's frame without its quotes).
fn tidy_report(text: &str) -> (String, std::collections::HashSet<String>) {
    let mut last: std::collections::HashMap<String, &str> = std::collections::HashMap::new();
    let mut names = std::collections::HashSet::new();
    for line in text.lines() {
        let frame = serde_json::from_str::<serde_json::Value>(line)
            .ok()
            .and_then(|v| v.get("frame").cloned());
        if let Some(frame) = frame {
            if let Some(name) = frame.as_str() {
                names.insert(name.to_string());
            }
            last.insert(frame.to_string(), line);
        }
    }
    let mut frames: Vec<(&String, &&str)> = last.iter().collect();
    frames.sort_by(|a, b| {
        plumbline::correct::natural_order(std::ffi::OsStr::new(a.0), std::ffi::OsStr::new(b.0))
    });
    (
        frames.iter().map(|(_, l)| format!("{l}\n")).collect(),
        names,
    )
}

/// How a folder's frames get their readings: by name, or by time at `--fps` (which timed readings
/// of stills need).
fn batch_readings<'a>(
    readings: &'a io::Readings,
    fps: Option<&str>,
    csv: &std::path::Path,
) -> Result<BatchReadings<'a>> {
    Ok(match readings {
        io::Readings::ByImage(_) if fps.is_some() => bail!(
            "--fps: {} matches readings to frames by name (an `image` column); --fps times the \
             frames for readings by time (`t`): leave it out",
            csv.display()
        ),
        io::Readings::ByImage(rows) => BatchReadings::ByImage(rows),
        io::Readings::ByTime(timed) => BatchReadings::ByIndex {
            timed,
            fps: fps.map(parse_rate).transpose()?.ok_or_else(|| {
                anyhow::anyhow!(
                    "--readings: {}: timed readings (`t`) of a folder of stills need --fps \
                     (frame i, in name order, is at i / FPS seconds)",
                    csv.display()
                )
            })?,
        },
    })
}

/// Whether the file at `path` starts as a still image plumbline reads (false where it cannot be
/// read: the reader names why).
fn starts_as_image(path: &std::path::Path) -> bool {
    file_head(path).is_ok_and(|head| plumbline::image::is_still_image(&head))
}

/// The first bytes of the file at `path`, as many as tell an image format from a video.
fn file_head(path: &std::path::Path) -> std::io::Result<Vec<u8>> {
    let mut head = Vec::new();
    let file = std::fs::File::open(path)?;
    std::io::Read::read_to_end(&mut std::io::Read::take(file, 64), &mut head)?;
    Ok(head)
}

/// `--fps`: a number or a fraction `N/D` (`30000/1001`, as `ffprobe` reports NTSC's 29.97).
fn parse_rate(text: &str) -> Result<f64> {
    let number = |t: &str| {
        t.trim().parse::<f64>().map_err(|_| {
            anyhow::anyhow!(
                "--fps {text:?}: not a frame rate (a number such as 25, or N/D such as 30000/1001)"
            )
        })
    };
    match text.split_once('/') {
        Some((n, d)) => {
            let (n, d) = (number(n)?, number(d)?);
            if d == 0.0 {
                bail!("--fps {text:?}: the fraction's denominator is 0");
            }
            Ok(n / d)
        }
        None => number(text),
    }
}

/// `--alpha DEG`: an angle as `--tilt` reads one, decimal or degrees-minutes-seconds.
fn parse_alpha(text: &str) -> Result<f64> {
    parse_angle_deg(text).map_err(|e| match e {
        plumbline::Error::Angle { message, .. } => {
            anyhow::anyhow!("--alpha {text:?}: not an angle in degrees: {message}")
        }
        other => other.into(),
    })
}

/// `--tilt THETA,PHI`.
fn parse_tilt(text: &str) -> Result<Reading> {
    let parts: Vec<&str> = text.split(',').collect();
    let [t, p] = parts[..] else {
        bail!(
            "--tilt {text:?}: expected THETA,PHI in degrees (two angles), got {} value(s)",
            parts.len()
        );
    };
    let theta = parse_angle_deg(t).with_context(|| "--tilt theta")?;
    let phi = parse_angle_deg(p).with_context(|| "--tilt phi")?;
    Reading::new(theta, phi).with_context(|| "--tilt")
}

/// Warp an image by a homography (input pixel -> output pixel), bilinear, one pass.
#[derive(clap::Args, Debug)]
pub(crate) struct WarpArgs {
    #[command(flatten)]
    backend: BackendArgs,
    /// Homography file (JSON: {"H": [[...], [...], [...]]}).
    #[arg(long, value_name = "H")]
    homography: PathBuf,
    /// Input image (PNG, JPEG, TIFF, PNM).
    #[arg(long, value_name = "IMG")]
    input: PathBuf,
    /// Output image; the extension picks the format.
    #[arg(long, value_name = "IMG")]
    output: PathBuf,
    /// Output size WxH (default: the input's).
    #[arg(long, value_name = "WxH", allow_hyphen_values = true)]
    size: Option<String>,
    #[command(flatten)]
    read: ReadArgs,
    #[command(flatten)]
    write: WriteArgs,
}

/// Runs `warp`.
pub(crate) fn run_warp(a: WarpArgs) -> Result<()> {
    guard(
        &[Some(&a.homography), Some(&a.input)],
        &[],
        &[Some(&a.output)],
    )?;
    io::check_output_kinds(&[&a.output], &[])?;
    format_for_path(&a.output)?;
    let size = a
        .size
        .as_deref()
        .map(|s| parse_size("--size", s))
        .transpose()?;
    if let Some(s) = size {
        plumbline::warp::check_output_size(s)?;
        // The frame budget bounds what is written as well as what is read.
        let budget = a.read.max_pixels()?;
        if u64::from(s.0) * u64::from(s.1) > budget {
            bail!(
                "--size: {}x{} is {} megapixels, over --max-megapixels {} (the budget of every \
                 frame read or written)",
                s.0,
                s.1,
                f64::from(s.0) * f64::from(s.1) / 1e6,
                a.read.max_megapixels
            );
        }
    }
    let h = io::read_homography(&a.homography)?;
    let src = read_image_with(&a.input, &a.read.options(None)?)?;
    check_output_type(&a.output, src.format)?;
    let out_size = size.unwrap_or((src.width, src.height));
    plumbline::image::check_output_fits(&a.output, src.format, out_size)?;
    let map = WarpMap::homography(&h, (src.width, src.height), out_size)
        .with_context(|| a.homography.display().to_string())?;
    if !map.shows_input() {
        anyhow::bail!(
            "{}: maps no pixel of the {}x{} input into the {}x{} output (the warped frame would be \
             all black): is the homography input -> output, and the --size right?",
            a.homography.display(),
            src.width,
            src.height,
            out_size.0,
            out_size.1
        );
    }
    // A homography of the caller's own: the orientation tag stays as the input's.
    let metadata = a.write.metadata(&a.input, false)?;
    let mut warper = Warper::for_choice(&a.backend.open()?, a.backend.backend)?;
    let img = warper
        .warp(&map, &src)
        .with_context(|| a.input.display().to_string())?;
    super::note_cpu_frames(warper.cpu_frames());
    write_image_with(&img, &a.output, &metadata)?;
    Ok(())
}
