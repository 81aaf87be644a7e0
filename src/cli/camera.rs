//! `plumbline calibrate-camera` (intrinsics and a lens model from chessboard photos),
//! `plumbline import-camera` (an OpenCV, ROS or Kalibr calibration converted to a camera file, its
//! model kept exactly unless a division fit is asked for) and `plumbline export-camera` (a camera
//! file written as OpenCV `FileStorage` YAML).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use plumbline::detect::files::expand_inputs;
use plumbline::geometry::{Camera, Distortion};
use plumbline::intrinsics::opencv::export::{fit_radtan, write_opencv};
use plumbline::intrinsics::opencv::{
    fit_division, read_calibration, CalibrationFormat, Disagreement, ImportOptions, ModelFamily,
    DEFAULT_KALIBR_CAMERA,
};
use plumbline::intrinsics::zhang::INTRINSIC_NAMES;
use plumbline::intrinsics::{calibrate_from_boards, write_calibrated_camera, LensModel};
use plumbline::io;

use super::{guard, parse_size, CameraArgs};

/// Camera intrinsics and a lens model from chessboard photos (Zhang's method).
#[derive(clap::Args, Debug)]
pub(crate) struct CalibrateArgs {
    /// Lens model to fit: division (the paper's, one lambda), radtan (OpenCV's k1, k2, p1, p2, k3),
    /// radtan8 (OpenCV's rational model, k1..k6, p1, p2) or equidistant (fisheye, k1..k4).
    #[arg(long, value_name = "MODEL", default_value = "division")]
    model: String,
    /// Inner corners of the board, COLSxROWS (e.g. 9x6).
    #[arg(long, value_name = "COLSxROWS")]
    board: String,
    /// Side of a square, metres.
    #[arg(long, value_name = "M", allow_hyphen_values = true)]
    square: f64,
    /// Camera file to write (with the quality figures).
    #[arg(long, value_name = "CAM")]
    output: PathBuf,
    /// Board photos (files or folders).
    #[arg(value_name = "IMAGES", required = true)]
    images: Vec<PathBuf>,
}

/// Decimals of a lens coefficient and its standard deviation in the summary line.
const COEFFICIENT_DECIMALS: usize = 5;

/// Runs `calibrate-camera`.
pub(crate) fn run_calibrate(a: CalibrateArgs, out: &mut dyn Write) -> Result<()> {
    let (cols, rows) = parse_size("--board", &a.board)?;
    let (cols, rows) = (cols as usize, rows as usize);
    let model: LensModel = a.model.parse()?;
    guard(&[], &a.images, &[Some(&a.output)])?;
    io::check_output_kinds(&[&a.output], &[])?;
    let files = expand_inputs(&a.images)?;
    // Views are named by file name in the camera file's per-view errors; one photo given twice
    // would count twice.
    super::check_names_distinct(&files)?;
    let cal = calibrate_from_boards(&files, cols, rows, a.square, model)?;
    for n in &cal.not_found {
        let _ = writeln!(std::io::stderr(), "note: {n}");
    }
    write_calibrated_camera(&a.output, &cal, (cols, rows, a.square))?;
    if let Some(w) = &cal.poor_fit {
        let _ = writeln!(std::io::stderr(), "warning: {w}");
    }
    let r = &cal.result;
    let names = r.parameter_names();
    let values = r.parameters();
    let with_std = |i: usize, decimals: usize| {
        format!(
            "{} {:.*} ± {:.*}",
            names[i], decimals, values[i], decimals, r.std[i]
        )
    };
    let pinhole: Vec<String> = (0..INTRINSIC_NAMES.len()).map(|i| with_std(i, 3)).collect();
    let lens: Vec<String> = (INTRINSIC_NAMES.len()..names.len())
        .map(|i| with_std(i, COEFFICIENT_DECIMALS))
        .collect();
    writeln!(
        out,
        "{}; {} model: {}",
        pinhole.join(", "),
        r.model,
        lens.join(", ")
    )?;
    for (n, rms, max) in &r.per_view {
        writeln!(out, "  {n:<24} rms {rms:.3} px  max {max:.3} px")?;
    }
    writeln!(
        out,
        "boards found {}/{}, RMS reprojection error {:.3} px; wrote {}",
        r.per_view.len(),
        files.len(),
        r.rms_px,
        a.output.display()
    )?;
    Ok(())
}

/// Convert a calibration made by OpenCV, ROS or Kalibr into a camera file, keeping its model exactly.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["opencv", "ros", "kalibr"])))]
pub(crate) struct ImportArgs {
    /// OpenCV cv::FileStorage YAML, XML or JSON: camera_matrix, distortion_coefficients (4, 5 or 8
    /// numbers), image_width, image_height; `distortion_model: fisheye` (or `equidistant`) for a
    /// cv::fisheye calibration.
    #[arg(long, value_name = "FILE")]
    opencv: Option<PathBuf>,
    /// ROS camera_info YAML: camera_matrix and distortion_coefficients as {rows, cols, data},
    /// distortion_model plumb_bob, rational_polynomial or equidistant.
    #[arg(long, value_name = "FILE")]
    ros: Option<PathBuf>,
    /// Kalibr camchain YAML: the camera's intrinsics [fu, fv, pu, pv], distortion_model (radtan,
    /// equidistant or none), distortion_coeffs and resolution.
    #[arg(long, value_name = "FILE")]
    kalibr: Option<PathBuf>,
    /// The camera of the Kalibr camchain to read (default cam0).
    #[arg(long, value_name = "camN", conflicts_with_all = ["opencv", "ros"])]
    camera_name: Option<String>,
    /// The model of a file that names none (an OpenCV file of four coefficients needs it: radtan
    /// without k3 and cv::fisheye both write four); where the file names one, the two must agree.
    #[arg(long, value_enum)]
    model: Option<ModelArg>,
    /// Fit the paper's one-parameter division model to the file's model instead of keeping it,
    /// reporting the largest disagreement in pixels.
    #[arg(long, value_enum)]
    fit: Option<ImportFit>,
    /// With --fit: the largest disagreement in pixels over the image accepted between the fitted
    /// model and the file's; a fit that disagrees more is refused (nothing written).
    #[arg(long, value_name = "PX", default_value_t = DEFAULT_MAX_DISAGREEMENT_PX, requires = "fit", allow_hyphen_values = true)]
    max_disagreement: f64,
    /// Camera file to write.
    #[arg(long, value_name = "CAM")]
    output: PathBuf,
}

/// `--model`: the distortion family of a file.
#[derive(clap::ValueEnum, Debug, Clone, Copy)]
enum ModelArg {
    /// OpenCV's radial-tangential model (4, 5 or 8 coefficients).
    Radtan,
    /// The equidistant fisheye model (cv::fisheye, 4 coefficients).
    Equidistant,
}

/// `import-camera --fit`: the model fitted to the file's.
#[derive(clap::ValueEnum, Debug, Clone, Copy)]
enum ImportFit {
    /// The one-parameter division model of the paper.
    Division,
}

/// `export-camera --fit`: the model fitted to a division camera.
#[derive(clap::ValueEnum, Debug, Clone, Copy)]
enum ExportFit {
    /// OpenCV's five-coefficient radial-tangential model (k1, k2, 0, 0, k3).
    Radtan,
}

/// A model's name and coefficients for the report.
fn describe(d: &Distortion) -> String {
    let c: Vec<String> = d.coefficients().iter().map(|v| format!("{v:?}")).collect();
    match d {
        Distortion::None => "no distortion".into(),
        _ => format!("{} [{}]", d.name(), c.join(", ")),
    }
}

/// Runs `import-camera`.
pub(crate) fn run_import(a: ImportArgs, out: &mut dyn Write) -> Result<()> {
    let (format, input) = match (&a.opencv, &a.ros, &a.kalibr) {
        (Some(f), _, _) => (CalibrationFormat::OpenCv, f),
        (_, Some(f), _) => (CalibrationFormat::Ros, f),
        (_, _, Some(f)) => (CalibrationFormat::Kalibr, f),
        _ => anyhow::bail!("give the calibration file with --opencv, --ros or --kalibr"),
    };
    guard(&[Some(input)], &[], &[Some(&a.output)])?;
    io::check_output_kinds(&[&a.output], &[])?;
    let options = ImportOptions {
        format,
        model: a.model.map(|m| match m {
            ModelArg::Radtan => ModelFamily::RadTan,
            ModelArg::Equidistant => ModelFamily::Equidistant,
        }),
        camera: a.camera_name.clone(),
    };
    let cal = read_calibration(input, &options)?;
    let source = match format {
        CalibrationFormat::Kalibr => format!(
            "{} {}",
            format.name(),
            a.camera_name.as_deref().unwrap_or(DEFAULT_KALIBR_CAMERA)
        ),
        _ => format.name().to_string(),
    };
    let (cam, how) = match a.fit {
        None => {
            let cam = cal.camera(&input.display().to_string())?;
            let how = format!(
                "{} kept exactly ({}), 0 px disagreement",
                describe(&cam.distortion),
                cal.model_name
            );
            (cam, how)
        }
        Some(ImportFit::Division) => {
            let (cam, worst) = fit_division(&cal)
                .with_context(|| format!("{}: fitting the division model", input.display()))?;
            check_disagreement(
                input,
                &format!("the division lambda {:.5} fitted", cam.distortion.lambda()),
                &worst,
                a.max_disagreement,
            )?;
            let how = format!(
                "division lambda {:.5} fitted to the file's {}: largest disagreement {:.3} px over the image (RMS {:.3} px)",
                cam.distortion.lambda(),
                describe(&cal.distortion),
                worst.max_px,
                worst.rms_px
            );
            (cam, how)
        }
    };
    // What the camera describes where the message's images are binned or cut: said whichever
    // model is written.
    let how = match &cal.published {
        Some(note) => format!("{how}; {note}"),
        None => how,
    };
    io::write_camera(&a.output, &cam)?;
    // Within the plausible range, yet off the image: a size from another resolution than K's.
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    if !((-0.5..=w - 0.5).contains(&cam.cx) && (-0.5..=h - 0.5).contains(&cam.cy)) {
        let _ = writeln!(
            std::io::stderr(),
            "warning: {}: the principal point ({:.1}, {:.1}) lies outside the {}x{} image: are the \
             image size and the camera matrix of one resolution?",
            input.display(),
            cam.cx,
            cam.cy,
            cam.width,
            cam.height
        );
    }
    writeln!(
        out,
        "{source}: fx {:.3}, fy {:.3}, cx {:.3}, cy {:.3}; {how}; wrote {}",
        cam.fx,
        cam.fy,
        cam.cx,
        cam.cy,
        a.output.display()
    )?;
    Ok(())
}

/// Write a camera file as OpenCV cv::FileStorage YAML (XML or JSON for a .xml or .json path).
#[derive(clap::Args, Debug)]
pub(crate) struct ExportArgs {
    #[command(flatten)]
    camera: CameraArgs,
    /// OpenCV file to write (FileStorage YAML; XML or JSON where the name ends in .xml or .json,
    /// as cv::FileStorage chooses; .gz is refused): image_width,
    /// image_height, camera_matrix and distortion_coefficients as opencv-matrix, and
    /// distortion_model (fisheye for an equidistant camera).
    #[arg(long, value_name = "FILE")]
    opencv: PathBuf,
    /// Fit OpenCV's five-coefficient model to a division camera (which OpenCV cannot describe),
    /// reporting the largest disagreement in pixels.
    #[arg(long, value_enum)]
    fit: Option<ExportFit>,
    /// With --fit: the largest disagreement in pixels over the image accepted between the fitted
    /// model and the camera's; a fit that disagrees more is refused (nothing written).
    #[arg(long, value_name = "PX", default_value_t = DEFAULT_MAX_DISAGREEMENT_PX, requires = "fit", allow_hyphen_values = true)]
    max_disagreement: f64,
}

/// `--max-disagreement`'s default, pixels: a fitted model further than this from the original
/// anywhere over the image is refused (OpenCV's own calibrations reproject to a few tenths).
const DEFAULT_MAX_DISAGREEMENT_PX: f64 = 1.0;

/// Refuses a fitted model that disagrees with the original by more than `limit` pixels
/// (`--max-disagreement`), naming the file, the fit and both figures; and a limit that is no
/// positive number.
fn check_disagreement(
    file: &std::path::Path,
    fit: &str,
    worst: &Disagreement,
    limit: f64,
) -> Result<()> {
    if !(limit.is_finite() && limit > 0.0) {
        anyhow::bail!("--max-disagreement: expected a positive number of pixels, got {limit}");
    }
    if worst.max_px > limit {
        anyhow::bail!(
            "{}: {fit} disagrees with it by up to {:.3} px over the image (RMS {:.3} px), more than \
             --max-disagreement {limit} px: the fitted camera would misplace pixels by that much \
             (give a larger --max-disagreement to write it anyway)",
            file.display(),
            worst.max_px,
            worst.rms_px
        );
    }
    Ok(())
}

/// Runs `export-camera`.
pub(crate) fn run_export(a: ExportArgs, out: &mut dyn Write) -> Result<()> {
    let input = &a.camera.camera;
    guard(&[Some(input)], &[], &[Some(&a.opencv)])?;
    io::check_output_kinds(&[&a.opencv], &[])?;
    let camera: Camera = a.camera.read()?;
    let (camera, how) = match (camera.distortion, a.fit) {
        (Distortion::Division { lambda }, None) => anyhow::bail!(
            "{}: the division model (lambda {lambda}) has no OpenCV counterpart; --fit radtan writes OpenCV's five-coefficient model fitted to it",
            input.display()
        ),
        (Distortion::Division { .. }, Some(ExportFit::Radtan)) => {
            let (fitted, worst) = fit_radtan(&camera).with_context(|| {
                format!("{}: fitting the radtan model", input.display())
            })?;
            check_disagreement(
                input,
                &format!("the fitted {}", describe(&fitted.distortion)),
                &worst,
                a.max_disagreement,
            )?;
            let how = format!(
                "{} fitted to the division lambda {}: largest disagreement {:.3} px over the image (RMS {:.3} px)",
                describe(&fitted.distortion),
                camera.distortion.lambda(),
                worst.max_px,
                worst.rms_px
            );
            (fitted, how)
        }
        (d, Some(ExportFit::Radtan)) => anyhow::bail!(
            "--fit radtan: {} is a {} camera, which OpenCV describes as it is (written exactly \
             without --fit); the fit is for the division model",
            input.display(),
            describe(&d)
        ),
        (d, None) => (camera, format!("{} written exactly", describe(&d))),
    };
    write_opencv(&a.opencv, &camera)?;
    writeln!(out, "{how}; wrote {}", a.opencv.display())?;
    Ok(())
}
