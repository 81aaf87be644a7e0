//! `plumbline calibrate`: fits `R_ic` from an observations file, or from plumb lines detected in
//! images (two rounds), and writes the calibration file.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nalgebra::Matrix3;
use plumbline::detect::files::{
    calibrate_from_images, expand_inputs, readings_for, write_detections,
};
use plumbline::detect::Detector;
use plumbline::geometry::rotation::{format_matrix, rotation_defect};
use plumbline::io;
use plumbline::solve::{calibrate, Calibration, ImageObservation, SolverOptions};

use super::{guard, progress, BackendArgs, CameraArgs, DetectArgs, ReadingsArgs};

/// Fit the mounting rotation R_ic from plumb lines (an observations file, or detected in images)
/// and inclinometer readings.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("lines").required(true).args(["observations", "images"])))]
pub(crate) struct Args {
    #[command(flatten)]
    camera: CameraArgs,
    /// Observations file (JSON: images with readings and plumb-line endpoints); or --images.
    #[arg(long, value_name = "OBS")]
    observations: Option<PathBuf>,
    /// Images (files or folders) to detect plumb lines in; needs --readings.
    #[arg(long, value_name = "DIR_OR_FILES", num_args = 1.., requires = "readings")]
    images: Vec<PathBuf>,
    #[command(flatten)]
    readings: ReadingsArgs,
    #[command(flatten)]
    detect: DetectArgs,
    #[command(flatten)]
    backend: BackendArgs,
    /// Also write the observations detected in --images.
    #[arg(long, value_name = "OBS")]
    observations_out: Option<PathBuf>,
    /// Where to write the calibration (JSON).
    #[arg(long, value_name = "CALIB")]
    output: PathBuf,
    /// Optional starting rotation, tried beside the automatic starts: nine numbers row-major
    /// ("1,0,0,0,0,1,0,-1,0", the paper's eq. 19) or a JSON file with an "R_ic" key.
    #[arg(long, value_name = "R", allow_hyphen_values = true)]
    initial: Option<String>,
    /// Use every line as given (plain least squares, no rejection of lines that are not plumb).
    #[arg(long)]
    no_robust: bool,
}

/// Runs `calibrate`.
pub(crate) fn run(a: Args, out: &mut dyn Write) -> Result<()> {
    let initial_file = a.initial.as_deref().map(Path::new).filter(|p| p.exists());
    guard(
        &[
            Some(&a.camera.camera),
            a.observations.as_deref(),
            a.readings.readings.as_deref(),
            initial_file,
        ],
        &a.images,
        &[Some(&a.output), a.observations_out.as_deref()],
    )?;
    super::check_kinds(&[Some(&a.output), a.observations_out.as_deref()], &[])?;
    let options = SolverOptions {
        initial: a.initial.as_deref().map(parse_initial).transpose()?,
        robust: !a.no_robust,
        ..SolverOptions::default()
    };
    let cam = a.camera.read()?;
    let (cal, views, first_round) = match &a.observations {
        Some(obs) => {
            // An observations file holds its readings and lines: flags for detection would be
            // silently unused.
            let unused = [
                ("--readings", a.readings.readings.is_some()),
                ("--counts-scale", a.readings.counts_scale.is_some()),
                ("--observations-out", a.observations_out.is_some()),
                ("--min-length", a.detect.min_length.is_some()),
            ];
            if let Some((flag, _)) = unused.iter().find(|(_, given)| *given) {
                bail!(
                    "{flag} applies to --images (detection); --observations {} holds each view's \
                     readings and lines already",
                    obs.display()
                );
            }
            let views = io::read_observations(obs)?;
            let cal = calibrate(&cam, &views, &options)
                .with_context(|| format!("calibrating from {}", obs.display()))?;
            (cal, views, None)
        }
        None => from_images(&a, cam, &options)?,
    };
    io::write_calibration(&a.output, &cal, &views)?;
    let roll = median_roll_deg(&cam, &cal, &views);
    summary(out, &cal, first_round.as_ref(), roll)?;
    if let Some(r) = roll.filter(|r| r.abs() > UPSIDE_DOWN_DEG) {
        let _ = writeln!(
            std::io::stderr(),
            "plumbline: warning: levelling turns these views by about {r:.0}°, so levelled frames \
             come out upside down from the camera's own image: right for a camera mounted upside \
             down; otherwise the readings' axes are swapped (theta and phi) or one sign is \
             flipped, which the plumb lines fit as well as the truth (check the readings file's \
             columns against the inclinometer's axes)"
        );
    }
    writeln!(out, "wrote {}", a.output.display())?;
    Ok(())
}

/// The camera's roll beyond which `calibrate` warns that levelled frames come out upside down,
/// degrees ([`plumbline::geometry::levelling::image_roll`]): readings with swapped axes or a flipped
/// sign fit a mounting a half-turn from the truth as well as the truth (measured on York Urban's
/// photos: 179.9° off, the residual unchanged), and only this shows it.
const UPSIDE_DOWN_DEG: f64 = 135.0;

/// The median over the views of the camera's roll, degrees (`None` where no view has one).
fn median_roll_deg(
    cam: &plumbline::geometry::Camera,
    cal: &Calibration,
    views: &[ImageObservation],
) -> Option<f64> {
    let mut rolls: Vec<f64> = views
        .iter()
        .filter_map(|v| {
            plumbline::geometry::levelling::image_roll(cam, &cal.r_ic, &v.reading)
                .ok()
                .flatten()
        })
        .map(f64::to_degrees)
        .collect();
    if rolls.is_empty() {
        return None;
    }
    // Near a half-turn the rolls straddle +-180°: taken about the first view's, then put back.
    let about = rolls[0];
    let within_half_turn = |d: f64| (d + 540.0).rem_euclid(360.0) - 180.0;
    rolls
        .iter_mut()
        .for_each(|r| *r = within_half_turn(*r - about));
    rolls.sort_by(f64::total_cmp);
    Some(within_half_turn(rolls[rolls.len() / 2] + about))
}

/// The first round of `--images`: its line counts per view, and the slant it searched where that
/// was not about the image vertical (a camera mounted rolled).
type FirstRound = (Vec<usize>, Option<f64>);

/// Detection in `--images`, then the two-round calibration; also the first round's line counts.
fn from_images(
    a: &Args,
    cam: plumbline::geometry::Camera,
    options: &SolverOptions,
) -> Result<(Calibration, Vec<ImageObservation>, Option<FirstRound>)> {
    let csv = a
        .readings
        .readings
        .as_deref()
        .context("--images needs --readings CSV")?;
    let files = expand_inputs(&a.images)?;
    super::check_names_distinct(&files)?;
    let rows = a.readings.read(csv)?;
    let per_file = readings_for(&files, &rows, csv)?;
    let unmatched = plumbline::correct::unmatched_readings(
        &files,
        &plumbline::correct::BatchReadings::ByImage(&rows),
    );
    let given = match &a.images[..] {
        [one] => one.clone(),
        _ => PathBuf::from("the --images given"),
    };
    super::correct::note_unmatched(&unmatched, &given);
    let mut detector = Detector::on(cam, a.detect.options(&cam)?, &a.backend.open()?)?;
    let start = std::time::Instant::now();
    let min_length = detector.options().min_length_px;
    let result = calibrate_from_images(&mut detector, &files, &per_file, options, |stage, d, t| {
        progress(stage, "images", d, t, start)
    })
    .map_err(|e| super::with_min_length_hint(e, min_length).context("calibrating from images"))?;
    if let Some(p) = &a.observations_out {
        write_detections(p, &result.detections)?;
    }
    Ok((
        result.calibration,
        result.observations,
        Some((result.first_round_lines, result.first_round_rolled_deg)),
    ))
}

/// The calibration's summary: `R_ic`, Euler angles, misalignment, counts, one line per view.
fn summary(
    out: &mut dyn Write,
    cal: &Calibration,
    first_round: Option<&FirstRound>,
    roll_deg: Option<f64>,
) -> Result<()> {
    write!(out, "R_ic =\n{}", format_matrix(&cal.r_ic, "  "))?;
    writeln!(out, "{}", cal.euler_summary())?;
    writeln!(
        out,
        "misalignment from the nearest axis-aligned mount: {:.4}°",
        cal.misalignment.to_degrees()
    )?;
    writeln!(
        out,
        "views used {}/{}, lines used {}/{} ({} rejected), residual RMS {:.3} px",
        cal.images_used,
        cal.images_total,
        cal.lines_used,
        cal.lines_total,
        cal.rejected.len(),
        cal.residual_rms_px
    )?;
    if let Some((_, Some(slant))) = first_round {
        let about = roll_deg.map_or(String::new(), |r| format!(", the camera rolled {r:.1}°"));
        writeln!(
            out,
            "first round: the plumb lines were found by the search {slant}° off the image vertical \
             (a camera mounted rolled about its optical axis{about}), without --initial"
        )?;
    }
    if let Some(r) = roll_deg {
        writeln!(
            out,
            "camera roll in the views (median): {r:.1}° (the turn levelling gives a frame)"
        )?;
    }
    for (i, v) in cal.views.iter().enumerate() {
        let first = first_round
            .map(|f| format!("  (first round {:>3})", f.0[i]))
            .unwrap_or_default();
        writeln!(
            out,
            "  {:<24} lines found {:>3}  used {:>3}  rms {:.3} px{first}",
            v.name, v.lines, v.used, v.rms_px
        )?;
    }
    Ok(())
}

/// `--initial`: nine numbers row-major, or a calibration-like JSON file with an `R_ic` key.
/// How far nine numbers given as `--initial` may be from a rotation, `|R^T R - I|` (Frobenius): a
/// rotation typed to three decimals is within 0.005; the solver orthonormalises what it is given.
const INITIAL_TOLERANCE: f64 = 0.05;

fn parse_initial(text: &str) -> Result<Matrix3<f64>> {
    let numbers: Vec<&str> = text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .collect();
    if numbers.len() == 9 && numbers.iter().all(|s| s.parse::<f64>().is_ok()) {
        let v: Vec<f64> = numbers.iter().filter_map(|s| s.parse().ok()).collect();
        let r = Matrix3::from_row_slice(&v);
        // Typed to a few decimals (0.7071) it is close to a rotation; twice one (determinant 8) is not.
        if let Some((err, det)) = rotation_defect(&r, INITIAL_TOLERANCE) {
            bail!(
                "--initial {text:?}: not a rotation matrix (|R^T R - I| = {err:.3}, det = {det:.3}); give \
                 one row-major, rows of unit length at right angles, e.g. 1,0,0,0,0,1,0,-1,0 (eq. 19)"
            );
        }
        return Ok(r);
    }
    let path = Path::new(text);
    if !path.exists() {
        bail!("--initial {text:?}: neither nine numbers nor an existing JSON file with an \"R_ic\" key");
    }
    io::read_calibration(path)
        .map(|c| c.r_ic)
        .with_context(|| format!("--initial {}", path.display()))
}
