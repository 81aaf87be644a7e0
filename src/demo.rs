//! `plumbline demo`: the main job end to end on a synthetic System 1 rig with a known `R_ic`.
//!
//! Builds the paper's System 1 (camera of eq. 22 with mild division distortion, the twelve readings of
//! Table 3a, `R_ic` of eq. 26), renders 10 plumb-line endpoints per view with 1 px noise plus a few lines
//! that are not plumb, writes the contract's files into the output folder, calibrates from them
//! exactly as `plumbline calibrate` would, and reports the true and recovered rotation.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::geometry::level;
use crate::geometry::rotation::{format_matrix, rotation_angle_between};
use crate::io;
use crate::solve::{calibrate, Calibration, SolverOptions};
use crate::synth::{self, SceneOptions};

/// Seed of the demo's synthetic scene.
pub const DEMO_SEED: u64 = 2018;
/// Fraction of non-plumb lines mixed into the demo's views.
pub const DEMO_OUTLIER_FRACTION: f64 = 0.2;

/// What the demo did.
#[derive(Debug, Clone)]
pub struct DemoReport {
    /// Human-readable report.
    pub text: String,
    /// Angle between the true and recovered `R_ic`, degrees.
    pub error_deg: f64,
    /// The calibration.
    pub calibration: Calibration,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Runs the demo, writing its files into `out_dir` (created if missing).
pub fn run_demo(out_dir: &Path) -> Result<DemoReport> {
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let camera = synth::system1_camera(true);
    let truth = synth::system1_r_ic();
    let readings = synth::system1_readings();
    let scene = SceneOptions {
        outlier_fraction: DEMO_OUTLIER_FRACTION,
        ..SceneOptions::default()
    };
    let (views, plumb) =
        synth::synthetic_observations(&camera, &truth, &readings, &scene, DEMO_SEED)?;

    let cam_path = out_dir.join("camera.json");
    let obs_path = out_dir.join("observations.json");
    let cal_path = out_dir.join("calibration.json");
    io::write_camera(&cam_path, &camera)?;
    io::write_observations(&obs_path, &views)?;

    // Calibrate from the files, as a user would.
    let camera_in = io::read_camera(&cam_path)?;
    let views_in = io::read_observations(&obs_path)?;
    let start = std::time::Instant::now();
    let cal = calibrate(&camera_in, &views_in, &SolverOptions::default())?;
    let solve_ms = start.elapsed().as_secs_f64() * 1e3;
    io::write_calibration(&cal_path, &cal, &views_in)?;

    let error_deg = rotation_angle_between(&cal.r_ic, &truth).to_degrees();
    let wrong_total = plumb.iter().flatten().filter(|p| !**p).count();
    let wrong_caught = cal
        .rejected
        .iter()
        .filter(|r| !plumb[r.image][r.line])
        .count();
    let plumb_dropped = cal.rejected.len() - wrong_caught;

    let mut t = String::new();
    let _ = writeln!(
        t,
        "plumbline demo: synthetic System 1 (Kong et al. 2018, eqs. 22 and 26, Table 3a)"
    );
    let _ = writeln!(
        t,
        "  camera {}x{}, fx={:.1} fy={:.1}, division lambda={}; {} views x {} lines, {} px endpoint noise, \
         {} lines not plumb",
        camera.width,
        camera.height,
        camera.fx,
        camera.fy,
        camera.distortion.lambda(),
        views.len(),
        scene.lines_per_view,
        scene.noise_px,
        wrong_total
    );
    let _ = writeln!(
        t,
        "  true R_ic:\n{}",
        format_matrix(&truth, "    ").trim_end()
    );
    let _ = writeln!(
        t,
        "  recovered R_ic (no initial guess):\n{}",
        format_matrix(&cal.r_ic, "    ").trim_end()
    );
    let _ = writeln!(t, "  {}", cal.euler_summary());
    let _ = writeln!(
        t,
        "  lines used {}/{}, rejected {} ({} of {} wrong lines caught, {} plumb lines dropped); \
         residual RMS {:.3} px; solve {:.1} ms",
        cal.lines_used,
        cal.lines_total,
        cal.rejected.len(),
        wrong_caught,
        wrong_total,
        plumb_dropped,
        cal.residual_rms_px,
        solve_ms
    );
    let h = level(&camera_in, &cal.r_ic, &views_in[2].reading, None, None)?.h12;
    let _ = writeln!(
        t,
        "  levelling homography H12 of view 3 (cf. eq. 28), undistorted input -> output pixel:\n{}",
        format_matrix(&(h / h[(2, 2)]), "    ").trim_end()
    );
    let _ = writeln!(
        t,
        "  ERROR: {:.4}° between true and recovered R_ic",
        error_deg
    );
    let _ = writeln!(t, "  files: {}", out_dir.display());
    Ok(DemoReport {
        text: t,
        error_deg,
        calibration: cal,
        files: vec![cam_path, obs_path, cal_path],
    })
}
