//! The `plumbline` command-line tool: a thin layer over the library (argument parsing, messages,
//! exit status). Every failure prints one line on stderr and exits non-zero.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use nalgebra::Matrix3;

use plumbline::geometry::rotation::format_matrix;
use plumbline::io;
use plumbline::solve::{calibrate, SolverOptions};

#[derive(Parser)]
#[command(
    name = "plumbline",
    version,
    about = "Calibrate a camera-inclinometer mount from plumb lines, and level tilted images"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit the mounting rotation R_ic from plumb-line observations and inclinometer readings.
    Calibrate {
        /// Camera file (JSON: width, height, fx, fy, cx, cy, distortion).
        #[arg(long, value_name = "CAM")]
        camera: PathBuf,
        /// Observations file (JSON: images with readings and plumb-line endpoints).
        #[arg(long, value_name = "OBS")]
        observations: PathBuf,
        /// Where to write the calibration (JSON).
        #[arg(long, value_name = "CALIB")]
        output: PathBuf,
        /// Optional starting rotation, tried beside the automatic starts: nine numbers row-major
        /// ("1,0,0,0,0,1,0,-1,0", the paper's eq. 19) or a JSON file with an "R_ic" key.
        #[arg(long, value_name = "R")]
        initial: Option<String>,
        /// Use every line as given (plain least squares, no rejection of lines that are not plumb).
        #[arg(long)]
        no_robust: bool,
    },
    /// Run the main job end to end on a synthetic System 1 rig with known truth.
    Demo {
        /// Folder for the demo's files.
        #[arg(long, value_name = "DIR", default_value = "plumbline-demo")]
        output: PathBuf,
    },
}

fn parse_initial(text: &str) -> Result<Matrix3<f64>> {
    let numbers: Vec<&str> = text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .collect();
    if numbers.len() == 9 && numbers.iter().all(|s| s.parse::<f64>().is_ok()) {
        let v: Vec<f64> = numbers.iter().filter_map(|s| s.parse().ok()).collect();
        return Ok(Matrix3::from_row_slice(&v));
    }
    let path = Path::new(text);
    if !path.exists() {
        bail!("--initial {text:?}: neither nine numbers nor an existing JSON file with an \"R_ic\" key");
    }
    io::read_calibration(path)
        .map(|c| c.r_ic)
        .with_context(|| format!("--initial {}", path.display()))
}

fn run(cli: Cli) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match cli.command {
        Command::Calibrate {
            camera,
            observations,
            output,
            initial,
            no_robust,
        } => {
            io::ensure_not_input(&output, &[&camera, &observations])?;
            let cam = io::read_camera(&camera)?;
            let views = io::read_observations(&observations)?;
            let options = SolverOptions {
                initial: initial.as_deref().map(parse_initial).transpose()?,
                robust: !no_robust,
                ..SolverOptions::default()
            };
            let cal = calibrate(&cam, &views, &options)
                .with_context(|| format!("calibrating from {}", observations.display()))?;
            io::write_calibration(&output, &cal, &views)?;
            let _ = write!(out, "R_ic =\n{}", format_matrix(&cal.r_ic, "  "));
            let _ = writeln!(out, "{}", cal.euler_summary());
            let _ = writeln!(
                out,
                "misalignment from the nearest axis-aligned mount: {:.4}°",
                cal.misalignment.to_degrees()
            );
            let _ = writeln!(
                out,
                "views used {}/{}, lines used {}/{} ({} rejected), residual RMS {:.3} px",
                cal.images_used,
                cal.images_total,
                cal.lines_used,
                cal.lines_total,
                cal.rejected.len(),
                cal.residual_rms_px
            );
            for v in &cal.views {
                let _ = writeln!(
                    out,
                    "  {:<24} lines {:>3}  used {:>3}  rms {:.3} px",
                    v.name, v.lines, v.used, v.rms_px
                );
            }
            let _ = writeln!(out, "wrote {}", output.display());
        }
        Command::Demo { output } => {
            let report = plumbline::demo::run_demo(&output)?;
            let _ = write!(out, "{}", report.text);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
