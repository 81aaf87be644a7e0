//! `plumbline demo`: the main job end to end on a synthetic System 1 rig with a known `R_ic`.
//!
//! Builds the paper's System 1 (camera of eq. 22 with mild division distortion, the twelve readings of
//! Table 3a, `R_ic` of eq. 26), renders 10 plumb-line endpoints per view with 1 px noise plus a few lines
//! that are not plumb, writes the contract's files into the output folder, calibrates from them
//! exactly as `plumbline calibrate` would, reports the true and recovered rotation, then renders a
//! tilted, distorted frame of the third view and levels it with the recovered calibration (GPU when
//! available), reporting how plumb its verticals come out.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::correct::{Corrector, CorrectorOptions};
use crate::error::{Error, Result};
use crate::geometry::level;
use crate::geometry::rotation::{format_matrix, rotation_angle_between};
use crate::image::{write_image, PixelFormat};
use crate::io;
use crate::render::StripeWall;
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
    // Level a rendered frame of the third view with the recovered calibration.
    let wall = StripeWall {
        supersample: 2,
        noise: 1.0,
        ..StripeWall::default()
    };
    let reading = views_in[2].reading;
    let frame = wall.render(&camera_in, &truth, &reading, PixelFormat::Rgb8, DEMO_SEED)?;
    let frame_path = out_dir.join("view03_tilted.png");
    let levelled_path = out_dir.join("view03_levelled.png");
    write_image(&frame, &frame_path)?;
    let mut corrector = Corrector::new(camera_in, cal.r_ic, CorrectorOptions::default())?;
    let start = std::time::Instant::now();
    let (levelled, h_used) = corrector.correct(&frame, &reading)?;
    let correct_ms = start.elapsed().as_secs_f64() * 1e3;
    write_image(&levelled, &levelled_path)?;
    // The true plumb lines (stripe edges) through the homography that was used.
    let (mut worst, mut edges): (f64, usize) = (0.0, 0);
    for x_g in wall.edge_positions(40) {
        let ends: Vec<_> = [-0.8, 0.8]
            .iter()
            .filter_map(|z| {
                wall.project(&camera_in, &truth, &reading, x_g, *z)
                    .ok()
                    .flatten()
            })
            .filter(|p| camera_in.contains(p, 0.0))
            .map(|p| {
                let u = camera_in.undistort_pixel(&p);
                let q = h_used * nalgebra::Vector3::new(u.x, u.y, 1.0);
                (q.x / q.z, q.y / q.z)
            })
            .collect();
        if let [a, b] = ends[..] {
            let len = (a.0 - b.0).hypot(a.1 - b.1);
            if len > 100.0 {
                worst = worst.max((a.0 - b.0).abs() / len);
                edges += 1;
            }
        }
    }
    let _ = writeln!(
        t,
        "  levelled a rendered {}x{} frame of view 3 in {:.0} ms ({}); its {} plumb lines lean at most \
         {:.1e} of their length afterwards",
        frame.width,
        frame.height,
        correct_ms,
        corrector.engine_name(),
        edges,
        worst
    );
    if let Some(reason) = corrector.fallback_reason() {
        let _ = writeln!(t, "  ({reason}; used the CPU backend)");
    }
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
        files: vec![cam_path, obs_path, cal_path, frame_path, levelled_path],
    })
}
