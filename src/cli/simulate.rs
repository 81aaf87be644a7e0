//! `plumbline simulate`: the perturbation experiment (Algorithm 2, Table 5, Figure 11).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use plumbline::experiments::report_dir::ReportDir;
use plumbline::experiments::simulate::{
    rendered_views, simulate, write_simulation_report, SimulateOptions,
};
use plumbline::io;

use super::{guard, progress, BackendArgs, CameraArgs};

/// The perturbation experiment (Algorithm 2): noisy calibrations per group of views, Table 5 and
/// Figure 11, on the given observations or on rendered street views.
#[derive(clap::Args, Debug)]
pub(crate) struct Args {
    #[command(flatten)]
    camera: CameraArgs,
    /// Observations to perturb (default: detect the lines of 12 rendered views of the camera
    /// mounted with System 1's R_ic at Table 3a's readings).
    #[arg(long, value_name = "OBS")]
    observations: Option<PathBuf>,
    /// Groups.
    #[arg(long, default_value_t = 5)]
    groups: usize,
    /// Views per group.
    #[arg(long, default_value_t = 5)]
    images: usize,
    /// Noise repetitions per group.
    #[arg(long, default_value_t = 10)]
    repetitions: usize,
    /// Standard deviation of the endpoint noise, pixels.
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    noise_px: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 2018)]
    seed: u64,
    #[command(flatten)]
    backend: BackendArgs,
    /// Report folder (report.md, report.json, figures).
    #[arg(long, value_name = "REPORT_DIR")]
    output: PathBuf,
}

/// The paper's Table 5 (b) average standard deviations (yaw, pitch, roll), degrees.
const PAPER_AVERAGE_STD_DEG: &str = "0.9276, 0.4029, 1.0732";

/// Runs `simulate`.
pub(crate) fn run(a: Args, out: &mut dyn Write) -> Result<()> {
    guard(
        &[Some(&a.camera.camera), a.observations.as_deref()],
        &[],
        &[Some(&a.output)],
    )?;
    // Checked before the (long) simulation: a folder of other files is refused up front.
    let report = ReportDir::open(&a.output, "simulate")?;
    let cam = a.camera.read()?;
    let options = SimulateOptions {
        groups: a.groups,
        images_per_group: a.images,
        repetitions: a.repetitions,
        noise_px: a.noise_px,
        seed: a.seed,
    };
    options.validate()?;
    let (views, truth, source) = match &a.observations {
        Some(obs) => {
            let views = io::read_observations(obs)?;
            // Checked before the noise is added: a line off this camera's image is the file's
            // fault, not a noisy endpoint's.
            plumbline::solve::check_observations(&cam, &views)
                .with_context(|| format!("--observations {}", obs.display()))?;
            (views, None, format!("Observations {}", obs.display()))
        }
        None => {
            let rendered = plumbline::synth::system1_readings().len();
            if a.images > rendered {
                return Err(plumbline::Error::setting(
                    "images_per_group",
                    format!(
                        "the number of views per group ({}) exceeds the {rendered} rendered views",
                        a.images
                    ),
                )
                .into());
            }
            let (views, truth) = rendered_views(&cam, &a.backend.open()?)?;
            let source = format!(
                "Lines detected in 12 rendered street views of the camera of {} mounted with System 1's \
                 R_ic (eq. 26) at the readings of Table 3a",
                a.camera.camera.display()
            );
            (views, Some(truth), source)
        }
    };
    let start = std::time::Instant::now();
    let sim = simulate(&cam, &views, truth, &options, |d, t| {
        progress("simulating", "calibrations", d, t, start)
    })?;
    let files = write_simulation_report(report, &sim, &source)?;
    let s = sim.average_std_deg;
    let failed: usize = sim.groups.iter().map(|g| g.failures.len()).sum();
    let failed = match (failed, sim.failed_groups()) {
        (0, _) => String::new(),
        (n, 0) => format!("; {n} calibration(s) failed (listed in the report)"),
        (n, g) => format!(
            "; {n} calibration(s) failed, {g} of {} groups in all or all but one repetition \
             (n/a, left out of the average)",
            sim.groups.len()
        ),
    };
    writeln!(
        out,
        "{} groups x {} views x {} repetitions, sigma {} px: average std yaw {:.4}°, pitch {:.4}°, roll {:.4}° \
         (paper: {PAPER_AVERAGE_STD_DEG}){failed}; calibrations {:.1} s",
        a.groups, a.images, a.repetitions, a.noise_px, s[0], s[1], s[2], sim.seconds
    )?;
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    writeln!(out, "wrote {}", names.join(", "))?;
    Ok(())
}
