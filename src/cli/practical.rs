//! `plumbline evaluate` (Algorithm 3) and `plumbline compare` (Table 7): the practical experiments,
//! which share their arguments.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use plumbline::experiments::practical::{compare, evaluate, PracticalOptions};
use plumbline::geometry::Camera;
use plumbline::Backend;

use super::{guard, BackendArgs, CameraArgs, DetectArgs};

/// The arguments `evaluate` and `compare` share.
#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    #[command(flatten)]
    camera: CameraArgs,
    /// Folder of images.
    #[arg(long, value_name = "DIR")]
    images: PathBuf,
    /// Readings CSV (image,theta,phi).
    #[arg(long, value_name = "CSV")]
    readings: PathBuf,
    #[command(flatten)]
    detect: DetectArgs,
    #[command(flatten)]
    backend: BackendArgs,
    /// Report folder.
    #[arg(long, value_name = "REPORT_DIR")]
    output: PathBuf,
}

impl Args {
    /// The camera, the experiment's settings and the open backend.
    fn open(&self) -> Result<(Camera, PracticalOptions, Backend)> {
        guard(
            &[
                Some(&self.camera.camera),
                Some(&self.images),
                Some(&self.readings),
            ],
            &[],
            &[Some(&self.output)],
        )?;
        let camera = self.camera.read()?;
        let options = PracticalOptions {
            detect: self.detect.options(&camera)?,
        };
        Ok((camera, options, self.backend.open()?))
    }
}

/// Notes on stderr the readings that name no image of the folder (as `correct` does): a photo
/// missing or renamed, or a file plumbline does not read, whose reading the experiment left unused.
fn note_unused_readings(a: &Args) {
    let (Ok(files), Ok(rows)) = (
        plumbline::correct::image_files(&a.images),
        plumbline::io::read_readings(&a.readings, &Default::default()),
    ) else {
        return;
    };
    let by_name = plumbline::correct::BatchReadings::ByImage(&rows);
    let unmatched = plumbline::correct::unmatched_readings(&files, &by_name);
    super::correct::note_unmatched(&unmatched, &a.images);
}

/// Runs `evaluate`.
pub(crate) fn run_evaluate(a: Args, out: &mut dyn Write) -> Result<()> {
    let (cam, options, backend) = a.open()?;
    let start = std::time::Instant::now();
    let min_length = options.detect.min_length_px;
    let ev = evaluate(&cam, &a.images, &a.readings, &a.output, &options, &backend)
        .map_err(|e| super::with_min_length_hint(e, min_length))?;
    writeln!(
        out,
        "calibrated on {} images, levelled {} held out: correction error E = {:.3} px over {} lines; {:.1} s",
        ev.calibration_images.len(),
        ev.held_out.len(),
        ev.correction_error_px,
        ev.held_out.iter().map(|h| h.detected_after.len()).sum::<usize>(),
        start.elapsed().as_secs_f64()
    )?;
    writeln!(out, "wrote {}", a.output.join("report.md").display())?;
    note_unused_readings(&a);
    Ok(())
}

/// Runs `compare`.
pub(crate) fn run_compare(a: Args, out: &mut dyn Write) -> Result<()> {
    let (cam, options, backend) = a.open()?;
    let min_length = options.detect.min_length_px;
    let results = compare(&cam, &a.images, &a.readings, &a.output, &options, &backend)
        .map_err(|e| super::with_min_length_hint(e, min_length))?;
    for r in &results {
        writeln!(
            out,
            "  {:<9} time {:8.3} s  correction error {:.3} px ({} lines)",
            r.name, r.time_s, r.correction_error_px, r.lines
        )?;
    }
    writeln!(out, "wrote {}", a.output.join("report.md").display())?;
    note_unused_readings(&a);
    Ok(())
}
