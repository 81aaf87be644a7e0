//! `plumbline detect`: finds plumb lines in images and writes them as an observations file, with
//! optional overlays.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use plumbline::detect::files::{
    detect_files, expand_inputs, readings_for, write_detections, FileDetection,
};
use plumbline::detect::overlay::draw_overlay;
use plumbline::detect::Detector;
use plumbline::geometry::Camera;
use plumbline::image::{read_image, write_image};
use plumbline::io;

use super::{
    check_names_distinct, guard, progress, BackendArgs, CameraArgs, DetectArgs, ReadingsArgs,
};

/// Find plumb lines in images and write them as an observations file.
#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    camera: CameraArgs,
    /// Calibration: with --readings, each view votes about its predicted vanishing point.
    #[arg(long, value_name = "CALIB")]
    calib: Option<PathBuf>,
    #[command(flatten)]
    readings: ReadingsArgs,
    #[command(flatten)]
    detect: DetectArgs,
    /// Observations file to write.
    #[arg(long, value_name = "OBS")]
    output: PathBuf,
    /// Folder for overlays: kept lines green, rejected red, one PNG per image.
    #[arg(long, value_name = "DIR")]
    overlay: Option<PathBuf>,
    /// Images (files or folders).
    #[arg(value_name = "IMAGE", required = true)]
    images: Vec<PathBuf>,
}

/// Runs `detect`.
pub(crate) fn run(a: Args, out: &mut dyn Write) -> Result<()> {
    let inputs = [
        Some(a.camera.camera.as_path()),
        a.calib.as_deref(),
        a.readings.readings.as_deref(),
    ];
    guard(&inputs, &a.images, &[Some(&a.output), a.overlay.as_deref()])?;
    super::check_kinds(&[Some(&a.output)], &[a.overlay.as_deref()])?;
    let files = expand_inputs(&a.images)?;
    check_names_distinct(&files)?;
    if let Some(dir) = &a.overlay {
        check_overlay_stems_distinct(&files)?;
        // Each overlay is an output of its own: not the observations file, not an input (a link
        // named like an overlay that points at an input would be replaced).
        let overlays: Vec<PathBuf> = files.iter().map(|f| overlay_path(dir, f)).collect();
        let mut outputs = vec![Some(a.output.as_path())];
        outputs.extend(overlays.iter().map(|p| Some(p.as_path())));
        guard(&inputs, &files, &outputs)?;
    }
    let cam = a.camera.read()?;
    let per_file = match &a.readings.readings {
        Some(csv) => Some(readings_for(&files, &a.readings.read(csv)?, csv)?),
        None => None,
    };
    let r_ic = a
        .calib
        .as_ref()
        .map(|c| io::read_calibration(c).map(|s| s.r_ic))
        .transpose()?;
    if r_ic.is_some() && per_file.is_none() {
        let _ = writeln!(
            std::io::stderr(),
            "note: --calib without --readings cannot predict vanishing points; detecting without it"
        );
    }
    let mut detector = Detector::on(cam, a.detect.options(&cam)?, &a.backend.open()?)?;
    let start = std::time::Instant::now();
    let found = detect_files(
        &mut detector,
        &files,
        per_file.as_deref(),
        r_ic.as_ref(),
        |d, t| progress("detecting", "images", d, t, start),
    )?;
    // Nothing to write where no image has a plumb line: refused before the file is written.
    if found.iter().all(|f| f.detection.plumb_lines().is_empty()) {
        bail!(
            "no plumb lines found in any image (none at least {} px long within {}° of the image \
             vertical); photograph long vertical edges or lower --min-length (a camera rolled further \
             about its optical axis, or portrait, needs --calib and --readings, whose vanishing \
             points turn the search toward them)",
            detector.options().min_length_px,
            detector.options().band_deg
        );
    }
    write_detections(&a.output, &found)?;
    if let Some(dir) = &a.overlay {
        write_overlays(dir, &cam, &found)?;
    }
    let mut total = (0, 0);
    for f in &found {
        let kept = f.detection.plumb_lines().len();
        total.0 += f.detection.lines.len();
        total.1 += kept;
        writeln!(
            out,
            "  {:<24} lines {:>4}  plumb {:>4}",
            f.name,
            f.detection.lines.len(),
            kept
        )?;
    }
    writeln!(
        out,
        "{} image(s): {} lines, {} plumb ({}); wrote {}",
        found.len(),
        total.0,
        total.1,
        detector.engine_name(),
        a.output.display()
    )?;
    Ok(())
}

/// Refuses, before any work, two images of one stem (`view01.jpg`, `view01.png`), whose overlays
/// would both be `view01.png`.
fn check_overlay_stems_distinct(files: &[PathBuf]) -> Result<()> {
    let mut stems = std::collections::HashMap::new();
    for f in files {
        if let Some(other) = stems.insert(io::file_stem_of(f), f) {
            bail!(
                "{} and {}: both overlays would be {}.png; give each image its own stem, or leave \
                 out --overlay",
                other.display(),
                f.display(),
                io::file_stem_of(f)
            );
        }
    }
    Ok(())
}

/// Where the overlay of `image` goes in `dir`: its stem, as a PNG.
fn overlay_path(dir: &std::path::Path, image: &std::path::Path) -> PathBuf {
    dir.join(format!("{}.png", io::file_stem_of(image)))
}

/// One overlay PNG per image in `dir`: kept lines green, rejected red.
fn write_overlays(dir: &std::path::Path, cam: &Camera, found: &[FileDetection]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for f in found {
        let frame = read_image(&f.path)?;
        let img = draw_overlay(&frame, cam, &f.detection);
        write_image(&img, &overlay_path(dir, &f.path))?;
    }
    Ok(())
}
