//! Statistical tests of the plumb-line solver on seeded synthetic rigs with known `R_ic`.
//!
//! Tolerances are named constants; every statistic is over many seeded trials, so the tests are
//! deterministic and a failure means the solver changed, not the dice.

use nalgebra::{Matrix3, Vector3};
use plumbline::geometry::rotation::{
    axis_aligned_rotations, rotation_angle_between, so3_exp, so3_log, EulerZyx,
};
use plumbline::geometry::{Camera, Distortion, Reading};
use plumbline::solve::{calibrate, Calibration, ImageObservation, SolverOptions, Start};
use plumbline::synth::{self, random_readings, Rng, SceneOptions};
use plumbline::Error;

/// Noise-free data must give `R_ic` to this many degrees.
const NOISE_FREE_TOLERANCE_DEG: f64 = 1e-6;
/// Median error over trials for 12 views x 10 lines at 1 px (the statistical floor).
const FLOOR_MEDIAN_DEG: f64 = 0.1;
/// Allowed growth of the median error with 25% wrong lines.
const OUTLIER_ERROR_RATIO: f64 = 1.5;
/// Window for the mean of delta^T C^-1 delta (chi-square with 3 dof has mean 3; the mean of 300
/// trials has standard deviation 0.14).
const CHI2_MEAN_RANGE: (f64, f64) = (2.6, 3.45);
/// A mount found without a guess must be this close (degrees).
const MOUNT_TOLERANCE_DEG: f64 = 0.5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn scene(noise_px: f64, outlier_fraction: f64) -> SceneOptions {
    SceneOptions {
        noise_px,
        outlier_fraction,
        ..SceneOptions::default()
    }
}

fn solve(views: &[ImageObservation]) -> Calibration {
    solve_with(&synth::system1_camera(true), views)
}

fn solve_with(cam: &Camera, views: &[ImageObservation]) -> Calibration {
    calibrate(cam, views, &SolverOptions::default()).expect("calibrates")
}

fn system1_trial(
    seed: u64,
    opts: &SceneOptions,
) -> (Calibration, Vec<ImageObservation>, Vec<Vec<bool>>) {
    trial_with(&synth::system1_camera(true), seed, opts)
}

/// System 1's camera with the other lens models, distorting about as much as its division lambda:
/// radtan with 5 coefficients (OpenCV's standard model), radtan with 8 (rational) and equidistant.
fn system1_lenses() -> Vec<Camera> {
    let base = synth::system1_camera(true);
    [
        Distortion::radtan(&[-0.1, 0.35, 0.0004, -0.0003, -0.8]).expect("radtan"),
        Distortion::radtan(&[0.9, 0.2, 0.0004, -0.0003, 0.01, 1.0, 0.3, 0.02]).expect("radtan8"),
        Distortion::Equidistant {
            coefficients: [-0.08, 0.05, -0.01, 0.002],
        },
    ]
    .into_iter()
    .map(|distortion| {
        let cam = Camera { distortion, ..base };
        cam.validate("system 1 lens").expect("valid lens");
        cam
    })
    .collect()
}

fn trial_with(
    cam: &Camera,
    seed: u64,
    opts: &SceneOptions,
) -> (Calibration, Vec<ImageObservation>, Vec<Vec<bool>>) {
    let (views, truth) = synth::synthetic_observations(
        cam,
        &synth::system1_r_ic(),
        &synth::system1_readings(),
        opts,
        seed,
    )
    .expect("scene");
    (solve_with(cam, &views), views, truth)
}

#[test]
fn every_lens_model_reaches_the_same_floor_with_honest_covariance() {
    let truth = synth::system1_r_ic();
    for cam in system1_lenses() {
        let name = format!("{:?}", cam.distortion);
        for seed in 0..10 {
            let (cal, _, _) = trial_with(&cam, seed, &scene(0.0, 0.0));
            let err = error_deg(&cal, &truth);
            assert!(
                err < NOISE_FREE_TOLERANCE_DEG,
                "{name} seed {seed}: {err:e}°"
            );
        }
        let mut errors = Vec::new();
        let mut chi2 = Vec::new();
        for seed in 0..300 {
            let (cal, _, _) = trial_with(&cam, 5000 + seed, &scene(1.0, 0.0));
            errors.push(error_deg(&cal, &truth));
            let delta = so3_log(&(cal.r_ic.transpose() * truth));
            let c_inv = cal.covariance_rad2.try_inverse().expect("invertible");
            chi2.push((delta.transpose() * c_inv * delta)[(0, 0)]);
        }
        let med = median(errors);
        let mean = chi2.iter().sum::<f64>() / chi2.len() as f64;
        eprintln!("{name}: 1 px median error {med:.4}°, mean chi2 {mean:.3} over 300 trials");
        assert!(med <= FLOOR_MEDIAN_DEG, "{name}: median {med}°");
        assert!(
            (CHI2_MEAN_RANGE.0..=CHI2_MEAN_RANGE.1).contains(&mean),
            "{name}: mean chi2 {mean}"
        );
    }
}

fn error_deg(cal: &Calibration, truth: &Matrix3<f64>) -> f64 {
    rotation_angle_between(&cal.r_ic, truth).to_degrees()
}

#[test]
fn noise_free_data_recover_r_ic_to_1e6_degrees() {
    for seed in 0..10 {
        let (cal, _, _) = system1_trial(seed, &scene(0.0, 0.0));
        let err = error_deg(&cal, &synth::system1_r_ic());
        assert!(err < NOISE_FREE_TOLERANCE_DEG, "seed {seed}: {err:e}°");
        assert!(
            cal.rejected.is_empty(),
            "noise-free lines rejected: {:?}",
            cal.rejected
        );
    }
}

#[test]
fn one_pixel_noise_reaches_the_statistical_floor() {
    let errors: Vec<f64> = (0..200)
        .map(|seed| {
            error_deg(
                &system1_trial(1000 + seed, &scene(1.0, 0.0)).0,
                &synth::system1_r_ic(),
            )
        })
        .collect();
    let med = median(errors.clone());
    eprintln!(
        "12 views x 10 lines, 1 px: median error {med:.4}°, max {:.4}°",
        errors.iter().cloned().fold(0.0, f64::max)
    );
    assert!(med <= FLOOR_MEDIAN_DEG, "median {med}°");
}

#[test]
fn covariance_is_honest() {
    let truth = synth::system1_r_ic();
    let mut chi2 = Vec::new();
    for seed in 0..300 {
        let (cal, _, _) = system1_trial(5000 + seed, &scene(1.0, 0.0));
        // R_true = R_est exp([delta]x)
        let delta = so3_log(&(cal.r_ic.transpose() * truth));
        let c_inv = cal
            .covariance_rad2
            .try_inverse()
            .expect("invertible covariance");
        chi2.push((delta.transpose() * c_inv * delta)[(0, 0)]);
    }
    let mean = chi2.iter().sum::<f64>() / chi2.len() as f64;
    eprintln!("mean delta^T C^-1 delta over 300 trials: {mean:.3}");
    assert!(
        (CHI2_MEAN_RANGE.0..=CHI2_MEAN_RANGE.1).contains(&mean),
        "mean chi2 {mean}"
    );
}

#[test]
fn euler_standard_deviations_match_the_spread_of_trials() {
    let trials: Vec<(Vector3<f64>, Vector3<f64>)> = (0..300)
        .map(|seed| {
            let (cal, _, _) = system1_trial(9000 + seed, &scene(1.0, 0.0));
            (cal.euler.as_vector(), cal.euler_std)
        })
        .collect();
    let n = trials.len() as f64;
    let mean = trials.iter().map(|t| t.0).sum::<Vector3<f64>>() / n;
    for k in 0..3 {
        let spread = (trials
            .iter()
            .map(|t| (t.0[k] - mean[k]).powi(2))
            .sum::<f64>()
            / (n - 1.0))
            .sqrt();
        let reported = trials.iter().map(|t| t.1[k]).sum::<f64>() / n;
        let ratio = reported / spread;
        eprintln!(
            "euler {k}: spread {:.4}°, reported {:.4}°",
            spread.to_degrees(),
            reported.to_degrees()
        );
        assert!(
            (0.8..1.25).contains(&ratio),
            "angle {k}: reported/spread = {ratio}"
        );
    }
    let truth = EulerZyx::from_matrix(&synth::system1_r_ic()).as_vector();
    assert!(
        (mean - truth).norm().to_degrees() < 0.02,
        "Euler means biased"
    );
}

/// Axis-aligned mounts whose camera optical axis is horizontal in the inclinometer frame.
fn horizontal_axis_mounts() -> Vec<Matrix3<f64>> {
    axis_aligned_rotations()
        .into_iter()
        .filter(|a| (a * Vector3::z()).z.abs() < 0.5)
        .collect()
}

#[test]
fn all_sixteen_mounts_are_found_without_a_guess() {
    let mounts = horizontal_axis_mounts();
    assert_eq!(mounts.len(), 16);
    let cam = synth::system1_camera(true);
    let mut rng = Rng::new(77);
    for (m, mount) in mounts.iter().enumerate() {
        for trial in 0..4 {
            // A few degrees of assembly error on top of the nominal mount.
            let error = rng.unit_vector() * rng.range(1.0, 5.0).to_radians();
            let truth = mount * so3_exp(&error);
            let readings = random_readings(10, 8.0, &mut rng);
            let (views, _) = synth::synthetic_observations(
                &cam,
                &truth,
                &readings,
                &scene(1.0, 0.0),
                rng.next_u64(),
            )
            .expect("scene");
            let cal = solve(&views);
            let err = error_deg(&cal, &truth);
            assert!(err < MOUNT_TOLERANCE_DEG, "mount {m} trial {trial}: {err}°");
            assert_ne!(cal.start, Start::Hint);
        }
    }
}

#[test]
fn a_quarter_of_wrong_lines_costs_little_accuracy_and_is_reported() {
    let truth = synth::system1_r_ic();
    let mut clean = Vec::new();
    let mut dirty = Vec::new();
    let (mut wrong, mut caught, mut plumb_dropped, mut plumb) = (0, 0, 0, 0);
    for seed in 0..150 {
        clean.push(error_deg(
            &system1_trial(20_000 + seed, &scene(1.0, 0.0)).0,
            &truth,
        ));
        let (cal, _, flags) = system1_trial(30_000 + seed, &scene(1.0, 0.25));
        dirty.push(error_deg(&cal, &truth));
        let rejected: std::collections::HashSet<(usize, usize)> =
            cal.rejected.iter().map(|r| (r.image, r.line)).collect();
        for (i, view) in flags.iter().enumerate() {
            for (k, &is_plumb) in view.iter().enumerate() {
                let r = rejected.contains(&(i, k));
                if is_plumb {
                    plumb += 1;
                    plumb_dropped += r as usize;
                } else {
                    wrong += 1;
                    caught += r as usize;
                }
            }
        }
    }
    let (mc, md) = (median(clean), median(dirty));
    eprintln!(
        "median error clean {mc:.4}°, 25% wrong {md:.4}° (x{:.2}); wrong lines caught {caught}/{wrong}, \
         plumb lines dropped {plumb_dropped}/{plumb}",
        md / mc
    );
    assert!(md <= OUTLIER_ERROR_RATIO * mc, "{md} vs {mc}");
    assert!(caught as f64 >= 0.95 * wrong as f64);
    assert!((plumb_dropped as f64) <= 0.02 * plumb as f64);
}

#[test]
fn the_papers_hint_is_accepted_but_not_needed() {
    let (_, views, _) = system1_trial(3, &scene(1.0, 0.0));
    let cam = synth::system1_camera(true);
    let auto = calibrate(&cam, &views, &SolverOptions::default()).expect("auto");
    let hinted = calibrate(
        &cam,
        &views,
        &SolverOptions {
            initial: Some(synth::system1_nominal_mount()),
            ..SolverOptions::default()
        },
    )
    .expect("hinted");
    let d = rotation_angle_between(&auto.r_ic, &hinted.r_ic);
    assert!(
        d < 1e-9,
        "hinted differs by {d:e} rad, start {:?}",
        hinted.start
    );
    // A wildly wrong hint does not lead the solver astray.
    let wrong = calibrate(
        &cam,
        &views,
        &SolverOptions {
            initial: Some(so3_exp(&Vector3::new(2.0, -1.0, 0.5))),
            ..SolverOptions::default()
        },
    )
    .expect("wrong hint");
    assert!(rotation_angle_between(&auto.r_ic, &wrong.r_ic) < 1e-9);
}

fn degenerate_message(readings: &[Reading], lines: usize) -> String {
    let cam = synth::system1_camera(true);
    let (views, _) = synth::synthetic_observations(
        &cam,
        &synth::system1_r_ic(),
        readings,
        &SceneOptions {
            lines_per_view: lines,
            ..scene(1.0, 0.0)
        },
        11,
    )
    .expect("scene");
    match calibrate(&cam, &views, &SolverOptions::default()) {
        Err(e @ Error::Degenerate(_)) => e.to_string(),
        other => panic!("expected a degenerate-input error, got {other:?}"),
    }
}

fn reading(t: f64, p: f64) -> Reading {
    Reading::new(t, p).expect("reading")
}

#[test]
fn degenerate_inputs_get_a_clear_error() {
    // All readings alike.
    let same: Vec<Reading> = (0..8).map(|_| reading(2.0, -1.0)).collect();
    let m = degenerate_message(&same, 10);
    assert!(m.contains("nearly identical") && m.contains("both"), "{m}");
    // Varying about one axis only (theta only; phi only; a diagonal line of tilts).
    for readings in [
        (0..8)
            .map(|k| reading(k as f64 - 4.0, 0.0))
            .collect::<Vec<_>>(),
        (0..8).map(|k| reading(1.0, k as f64 - 4.0)).collect(),
        (0..8)
            .map(|k| reading(k as f64 - 4.0, 0.5 * (k as f64) - 1.0))
            .collect(),
    ] {
        let m = degenerate_message(&readings, 10);
        assert!(m.contains("one axis only"), "{m}");
    }
    // One view only; two (whose readings always lie on one tilt line), even tilted about both
    // axes.
    let m = degenerate_message(&[reading(1.0, 2.0)], 10);
    assert!(m.contains("at least 3"), "{m}");
    let m = degenerate_message(&[reading(1.0, 2.0), reading(-4.0, -3.0)], 10);
    assert!(
        m.contains("two views cannot fix") && m.contains("at least 3"),
        "{m}"
    );
    // Too few lines.
    let m = degenerate_message(
        &[reading(1.0, 2.0), reading(-3.0, 0.5), reading(2.0, -4.0)],
        1,
    );
    assert!(m.contains("plumb line"), "{m}");
}

#[test]
fn lines_that_agree_with_no_mounting_are_refused() {
    let cam = synth::system1_camera(true);
    let (views, _) = synth::synthetic_observations(
        &cam,
        &synth::system1_r_ic(),
        &synth::system1_readings(),
        &SceneOptions {
            outlier_fraction: 1.0,
            outlier_tilt_deg: (10.0, 60.0),
            ..scene(1.0, 0.0)
        },
        5,
    )
    .expect("scene");
    let e = calibrate(&cam, &views, &SolverOptions::default()).expect_err("must refuse");
    assert!(matches!(e, Error::Degenerate(_)), "{e}");
}

#[test]
fn bad_lines_are_named() {
    let (_, mut views, _) = system1_trial(4, &scene(1.0, 0.0));
    let cam = synth::system1_camera(true);
    views[3].lines[2] = [f64::NAN, 1.0, 2.0, 3.0];
    let e = calibrate(&cam, &views, &SolverOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("view04") && e.contains("line 3") && e.contains("finite"),
        "{e}"
    );
    views[3].lines[2] = [10.0, 10.0, 10.5, 10.5];
    let e = calibrate(&cam, &views, &SolverOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("shorter"), "{e}");
    views[3].lines[2] = [10.0, 10.0, 9000.0, 10.5];
    let e = calibrate(&cam, &views, &SolverOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside"), "{e}");
}

/// A view given twice (the same reading and the same lines) counted twice and shrank every reported
/// standard deviation by about sqrt(2) though it is no new evidence: refused, naming both; the same
/// lines under another reading are another view.
#[test]
fn a_view_given_twice_is_refused_naming_both() {
    let cam = synth::system1_camera(true);
    let (_, views, _) = system1_trial(4, &scene(0.3, 0.0));
    let mut twice = views.clone();
    twice.push(views[2].clone());
    let message = calibrate(&cam, &twice, &SolverOptions::default())
        .expect_err("a repeated view was not refused")
        .to_string();
    assert!(
        message.contains("(#3)")
            && message.contains(&format!("(#{})", twice.len()))
            && message.contains("one view given twice"),
        "{message}"
    );
    let mut moved = views[2].clone();
    moved.reading = reading(moved.reading.theta_deg + 1.0, moved.reading.phi_deg);
    twice.pop();
    twice.push(moved);
    assert!(calibrate(&cam, &twice, &SolverOptions::default()).is_ok());
}

/// A 640x480 camera (York Urban's intrinsics) rendered at Table 3a's views 7-12: 4-17 short lines
/// per view leave each view's vanishing direction degrees off, and Wahba's start on them pinned the
/// mounting's turn about the up direction 43° off the truth; the solver converged there with a
/// standard deviation of 0.25° and no warning. With the turned starts it finds the true basin too,
/// and refuses the two as ambiguous, or lands within `MAX_START_ERROR_DEG` of the truth.
#[test]
fn a_start_turned_about_the_up_direction_finds_the_basin_wahba_misses() {
    /// Largest error of a calibration that is not refused, degrees.
    const MAX_START_ERROR_DEG: f64 = 2.0;
    let cam = Camera::new(
        640,
        480,
        674.918,
        674.918,
        306.551,
        250.454,
        Distortion::None,
    )
    .expect("camera");
    let (views, truth) =
        plumbline::experiments::simulate::rendered_views(&cam, &plumbline::Backend::Cpu)
            .expect("views");
    match calibrate(&cam, &views[6..12], &SolverOptions::default()) {
        Err(Error::Degenerate(m)) => {
            assert!(m.contains("two mountings"), "{m}");
        }
        Err(e) => panic!("{e}"),
        Ok(cal) => {
            let err = error_deg(&cal, &truth);
            assert!(err <= MAX_START_ERROR_DEG, "{err}° from the truth");
        }
    }
}
