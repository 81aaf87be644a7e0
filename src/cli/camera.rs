//! `plumbline calibrate-camera` (intrinsics and a lens model from chessboard photos) and
//! `plumbline import-camera` (an OpenCV calibration converted to a camera file).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use plumbline::detect::files::expand_inputs;
use plumbline::intrinsics::opencv::{fit_division, read_opencv};
use plumbline::intrinsics::zhang::INTRINSIC_NAMES;
use plumbline::intrinsics::{calibrate_from_boards, write_calibrated_camera, LensModel};
use plumbline::io;

use super::{guard, parse_size};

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
    let files = expand_inputs(&a.images)?;
    let cal = calibrate_from_boards(&files, cols, rows, a.square, model)?;
    for n in &cal.not_found {
        let _ = writeln!(std::io::stderr(), "note: {n}");
    }
    write_calibrated_camera(&a.output, &cal, (cols, rows, a.square))?;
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

/// Convert an OpenCV calibration (YAML or JSON) into a camera file, fitting the division lambda.
#[derive(clap::Args, Debug)]
pub(crate) struct ImportArgs {
    /// OpenCV calibration: camera_matrix, distortion_coefficients, image_width / image_height.
    #[arg(long, value_name = "FILE")]
    opencv: PathBuf,
    /// Camera file to write.
    #[arg(long, value_name = "CAM")]
    output: PathBuf,
}

/// Runs `import-camera`.
pub(crate) fn run_import(a: ImportArgs, out: &mut dyn Write) -> Result<()> {
    guard(&[Some(&a.opencv)], &[], &[Some(&a.output)])?;
    let cal = read_opencv(&a.opencv)?;
    let (cam, worst) = fit_division(&cal)?;
    io::write_camera(&a.output, &cam)?;
    writeln!(
        out,
        "fx {:.3}, fy {:.3}, cx {:.3}, cy {:.3}; division lambda {:.5} fitted to OpenCV's k1..k6, p1, p2: \
         largest disagreement {:.3} px over the image (RMS {:.3} px); wrote {}",
        cam.fx,
        cam.fy,
        cam.cx,
        cam.cy,
        cam.distortion.lambda(),
        worst.max_px,
        worst.rms_px,
        a.output.display()
    )?;
    Ok(())
}
