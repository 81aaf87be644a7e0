//! The `plumbline` command-line tool: a thin layer over the library. This file parses the command
//! line and dispatches to one function per command (`src/cli/`); every failure prints one line on
//! stderr and exits non-zero, and a closed stdout (`plumbline ... | head`) ends quietly with status 0.

mod cli;

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use cli::{calibrate, camera, correct, demo, detect, devices, practical, simulate};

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
    /// Fit the mounting rotation R_ic from plumb lines (an observations file, or detected in images)
    /// and inclinometer readings.
    Calibrate(calibrate::Args),
    /// Find plumb lines in images and write them as an observations file.
    Detect(detect::Args),
    /// The perturbation experiment (Algorithm 2): noisy calibrations per group of views, Table 5 and
    /// Figure 11, on the given observations or on rendered street views.
    Simulate(simulate::Args),
    /// The practical experiment (Algorithm 3): calibrate on 2/3 of the images, level the rest,
    /// report the lines before and after (Tables 4 and 6) and the correction error of eq. (30).
    Evaluate(practical::Args),
    /// Table 7: the proposed levelling beside the PCA, Hough and Radon image-only baselines on the
    /// held-out images: time and correction error per method, corrected frames per method.
    Compare(practical::Args),
    /// Camera intrinsics and a lens model (division, radtan, radtan8, equidistant) from chessboard
    /// photos (Zhang's method).
    CalibrateCamera(camera::CalibrateArgs),
    /// Convert an OpenCV, ROS or Kalibr calibration into a camera file, keeping its model exactly
    /// (radtan or equidistant); `--fit division` fits the division lambda instead.
    ImportCamera(camera::ImportArgs),
    /// Write a camera file as OpenCV cv::FileStorage YAML, or XML or JSON for a `.xml` or `.json` path (`--fit radtan` for a division camera).
    ExportCamera(camera::ExportArgs),
    /// List the GPU adapters wgpu can open.
    Devices,
    /// Warp an image by a homography (input pixel -> output pixel), bilinear, one pass.
    Warp(correct::WarpArgs),
    /// Level tilted frames: undistortion and the levelling homography in one resampling pass.
    Correct(correct::CorrectArgs),
    /// Run the main job end to end on the project's rendered views with known truth (assets/scene)
    Demo(demo::Args),
}

/// Runs one command, writing its report to `out`.
fn run(command: Command, out: &mut dyn Write) -> anyhow::Result<()> {
    match command {
        Command::Calibrate(a) => calibrate::run(a, out),
        Command::Detect(a) => detect::run(a, out),
        Command::Simulate(a) => simulate::run(a, out),
        Command::Evaluate(a) => practical::run_evaluate(a, out),
        Command::Compare(a) => practical::run_compare(a, out),
        Command::CalibrateCamera(a) => camera::run_calibrate(a, out),
        Command::ImportCamera(a) => camera::run_import(a, out),
        Command::ExportCamera(a) => camera::run_export(a, out),
        Command::Devices => devices::run(out),
        Command::Warp(a) => correct::run_warp(a),
        Command::Correct(a) => correct::run_correct(a, out),
        Command::Demo(a) => demo::run(a, out),
    }?;
    out.flush()?;
    Ok(())
}

/// Whether the failure is stdout closed under us (`plumbline ... | head`): not an error.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    let broken = |io: &std::io::Error| io.kind() == std::io::ErrorKind::BrokenPipe;
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some_and(broken)
            || c.downcast_ref::<plumbline::Error>()
                .and_then(plumbline::Error::io_error)
                .is_some_and(broken)
    })
}

/// The one line printed for a failure: the library's message, with the flag that set a bad setting.
fn message(e: &anyhow::Error) -> String {
    let flag = e
        .chain()
        .find_map(|c| match c.downcast_ref::<plumbline::Error>() {
            Some(plumbline::Error::Setting { field, .. }) => cli::flag_for_setting(field),
            _ => None,
        });
    let text = format!("{e:#}");
    let text = match flag {
        Some(f) if !text.contains(f) => format!("{f}: {text}"),
        _ => text,
    };
    cli::within_line(text)
}

fn main() -> ExitCode {
    plumbline::backend::quiet_device_select();
    let cli = Cli::parse();
    cli::remove_temporaries_on_signals();
    let mut out = std::io::stdout().lock();
    let result = run(cli.command, &mut out);
    if cli::stopping_on_signal() {
        // A signal's handler is stopping the run (its ffmpeg killed, so this run failed for that):
        // it exits with 128 + the signal once the temporaries are gone.
        loop {
            std::thread::park();
        }
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {}", message(&e));
            ExitCode::FAILURE
        }
    }
}
