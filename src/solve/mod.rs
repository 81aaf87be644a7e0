//! The plumb-line solver for the inclinometer assembly error `R_ic` (eq. 18).
//!
//! Pipeline of [`calibrate`]:
//! 1. validate the views and lines, and refuse data that cannot determine `R_ic` (too few views or
//!    lines, readings all alike, or readings that vary about one axis only, which leave a half-turn
//!    ambiguity);
//! 2. start without a guess: per-view vertical vanishing directions, Wahba's closed form for both signs,
//!    plus the user's hint if any ([`init`]);
//! 3. robust Levenberg-Marquardt on SO(3) (Cauchy loss) from each start, keep the lowest cost, and refuse
//!    to choose when two different rotations explain the lines equally well ([`lm`]);
//! 4. reject lines whose residual exceeds [`SolverOptions::outlier_sigmas`] robust standard deviations,
//!    and refit by plain least squares on the rest;
//! 5. covariance `sigma^2 (J^T J)^-1` of the right perturbation `R_true = R_est exp([delta]x)`, Euler angles
//!    and their standard deviations by first-order propagation.

pub mod init;
pub mod lm;
pub mod residual;

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{Error, Result};
use crate::geometry::rotation::{
    nearest_axis_aligned, orthonormalize, rotation_angle_between, so3_exp, EulerZyx,
};
use crate::geometry::{Camera, Reading};
use init::{vertical_vanishing_direction, wahba};
use lm::{levenberg_marquardt, Loss, Problem};
pub use residual::PlumbLine;

/// Shortest accepted line, pixels: shorter ones carry no usable direction.
pub const MIN_LINE_LENGTH_PX: f64 = 2.0;
/// How far outside the image (pixels) an endpoint may lie, for sub-pixel fits at the border.
pub const ENDPOINT_MARGIN_PX: f64 = 2.0;
/// Fewest lines over all views.
pub const MIN_TOTAL_LINES: usize = 6;
/// Fewest views with lines.
pub const MIN_VIEWS: usize = 2;
/// Fewest views whose readings can fix `R_ic`: two always lie on one tilt line (see
/// [`MIN_TILT_SPREAD_DEG`]).
pub const MIN_VIEWS_TILTED: usize = 3;
/// Least spread of the views' vertical directions, degrees, both overall and out of their best-fit
/// great circle (the "one axis only" case); below it the data cannot fix `R_ic`.
pub const MIN_TILT_SPREAD_DEG: f64 = 0.5;
/// Two solutions further apart than this (degrees) whose costs are within [`AMBIGUITY_COST_RATIO`]
/// make the data ambiguous.
pub const AMBIGUITY_MIN_ANGLE_DEG: f64 = 5.0;
/// Cost ratio under which a distinct second solution is as good as the best.
pub const AMBIGUITY_COST_RATIO: f64 = 2.0;

/// [`AMBIGUITY_COST_RATIO`] where one of the two comes from a turned start ([`TURNED_STARTS`]).
pub const AMBIGUITY_TURNED_COST_RATIO: f64 = 1.5;
/// Largest acceptable standard deviation (degrees) of any rotation component.
pub const MAX_STD_DEG: f64 = 10.0;
/// Least fraction of lines that must be inliers.
pub const MIN_INLIER_FRACTION: f64 = 0.5;
/// Iterations every start gets before the starts are compared.
const SCREEN_ITERATIONS: usize = 8;

/// Turns of each Wahba start about the readings' mean up direction, tried as further starts (every
/// `360 / (TURNED_STARTS + 1)` degrees). Wahba's form pins the mounting's turn about the up
/// direction only through the spread of the tilts (a few degrees), against per-view vanishing
/// directions that short or few lines leave degrees off: with a 640x480 camera and 4-17 lines per
/// view it started 40° off and converged there, with a tight spread and no warning, where a
/// start in the true basin found two mountings that explain the lines equally well.
pub const TURNED_STARTS: usize = 11;
/// A start whose screened cost exceeds the best final cost by this factor is not pursued.
const SCREEN_DISMISS_RATIO: f64 = 2.0 * AMBIGUITY_COST_RATIO;
/// Rounds of outlier classification and refit.
const REJECTION_ROUNDS: usize = 6;
/// MAD -> standard deviation for a Gaussian.
const MAD_TO_SIGMA: f64 = 1.4826;

/// One view: a name, its inclinometer reading and its plumb lines (raw pixels).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageObservation {
    /// Image name (for messages and reports).
    pub name: String,
    /// Inclinometer reading at capture.
    pub reading: Reading,
    /// Plumb-line endpoints `[x1, y1, x2, y2]` in raw (distorted) pixels.
    pub lines: Vec<[f64; 4]>,
}

/// Solver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverOptions {
    /// Optional starting rotation (e.g. the paper's eq. 19 or 20). It is tried beside the automatic
    /// starts, never instead of them.
    pub initial: Option<Matrix3<f64>>,
    /// Reject lines that are not plumb (robust loss plus outlier rejection). Default on.
    pub robust: bool,
    /// Scale of the Cauchy loss, pixels.
    pub cauchy_scale_px: f64,
    /// Lines with a residual beyond this many robust standard deviations are rejected.
    pub outlier_sigmas: f64,
    /// Rejection threshold floor, pixels (so noise-free data keep all their lines).
    pub outlier_floor_px: f64,
    /// Inlier threshold of the vanishing-direction search, pixels.
    pub vanishing_inlier_px: f64,
    /// Iteration limit of each Levenberg-Marquardt run.
    pub max_iterations: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            initial: None,
            robust: true,
            cauchy_scale_px: 3.0,
            outlier_sigmas: 3.0,
            outlier_floor_px: 0.01,
            vanishing_inlier_px: 3.0,
            max_iterations: 100,
        }
    }
}

/// A line the solver did not use.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectedLine {
    /// Index of its view in the input.
    pub image: usize,
    /// Index of the line in its view.
    pub line: usize,
    /// Its weighted residual under the final `R_ic`, pixels.
    pub residual_px: f64,
}

/// Per-view summary.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewSummary {
    /// The view's name.
    pub name: String,
    /// Lines given.
    pub lines: usize,
    /// Lines used.
    pub used: usize,
    /// RMS weighted residual of the used lines, pixels (0 when none).
    pub rms_px: f64,
}

/// Which start the final solution came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// Wahba's closed form on the vanishing directions.
    Wahba,
    /// Wahba's closed form with the vanishing directions' sign flipped.
    WahbaFlipped,
    /// One of Wahba's forms turned about the mean up direction ([`TURNED_STARTS`]).
    WahbaTurned,
    /// The user's hint.
    Hint,
}

/// The calibration: `R_ic`, its uncertainty, and what a user needs to judge it.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Camera -> inclinometer rotation, `X_i = R_ic X_c` (eq. 1).
    pub r_ic: Matrix3<f64>,
    /// Covariance (rad^2) of `delta` in `R_true = R_ic exp([delta]x)`.
    pub covariance_rad2: Matrix3<f64>,
    /// `R_ic` as Z-Y-X Euler angles (see [`crate::geometry::rotation`]).
    pub euler: EulerZyx,
    /// Standard deviations of yaw, pitch, roll, radians.
    pub euler_std: Vector3<f64>,
    /// Estimated endpoint noise, pixels: `sqrt(SSR / (lines - 3))` over the used lines.
    pub sigma_px: f64,
    /// RMS weighted residual of the used lines, pixels.
    pub residual_rms_px: f64,
    /// Views given / used (with at least one used line).
    pub images_total: usize,
    /// Views with at least one used line.
    pub images_used: usize,
    /// Lines given.
    pub lines_total: usize,
    /// Lines used.
    pub lines_used: usize,
    /// Lines rejected as not plumb.
    pub rejected: Vec<RejectedLine>,
    /// Per-view summary.
    pub views: Vec<ViewSummary>,
    /// The axis-aligned mount nearest to `R_ic`.
    pub nearest_mount: Matrix3<f64>,
    /// Angle between `R_ic` and that mount, radians (the assembly error proper).
    pub misalignment: f64,
    /// Which start won.
    pub start: Start,
    /// Levenberg-Marquardt iterations, all runs together.
    pub iterations: usize,
}

impl Calibration {
    /// One line: the Euler angles with their standard deviations, degrees.
    pub fn euler_summary(&self) -> String {
        let (e, s) = (self.euler, self.euler_std.map(f64::to_degrees));
        format!(
            "Euler ZYX (deg): yaw {:.4} ± {:.4}, pitch {:.4} ± {:.4}, roll {:.4} ± {:.4}",
            e.yaw.to_degrees(),
            s.x,
            e.pitch.to_degrees(),
            s.y,
            e.roll.to_degrees(),
            s.z
        )
    }

    /// Standard deviations (radians) of `delta` along the camera axes.
    pub fn rotation_std(&self) -> Vector3<f64> {
        self.covariance_rad2.diagonal().map(|v| v.max(0.0).sqrt())
    }
}

/// Validates the views and turns their lines into solver lines; returns the lines and the up vectors.
/// Refuses a view given twice (the same reading and the same lines, not none): counted twice, its
/// lines halve the covariance of the fit as new views would (the standard deviations shrank by
/// 1.43, about `sqrt(2)`, for a set given twice), though they are no new evidence. The
/// observations file refuses an image named twice; this catches views built in memory.
fn check_views_distinct(images: &[ImageObservation]) -> Result<()> {
    let key = |v: &ImageObservation| -> Vec<u64> {
        [v.reading.theta_deg, v.reading.phi_deg]
            .into_iter()
            .chain(v.lines.iter().flatten().copied())
            .map(f64::to_bits)
            .collect()
    };
    let mut seen: std::collections::HashMap<Vec<u64>, usize> = std::collections::HashMap::new();
    for (i, v) in images.iter().enumerate() {
        if v.lines.is_empty() {
            continue;
        }
        if let Some(j) = seen.insert(key(v), i) {
            return Err(Error::invalid(
                format!(
                    "images {:?} (#{}) and {:?} (#{})",
                    images[j].name,
                    j + 1,
                    v.name,
                    i + 1
                ),
                "are one view given twice (the same reading and the same lines): counted twice, \
                 its lines would shrink the reported uncertainty as new views would; give each \
                 view once",
            ));
        }
    }
    Ok(())
}

/// Checks observations as the solver reads them, naming the image and line at fault: finite
/// endpoints inside the camera's image (within [`ENDPOINT_MARGIN_PX`]), lines at least
/// [`MIN_LINE_LENGTH_PX`] long and readings inside the sensor's domain. For a caller that perturbs
/// the lines first (the perturbation experiment), whose calibrations would blame the noise.
pub fn check_observations(camera: &Camera, images: &[ImageObservation]) -> Result<()> {
    prepare(camera, images).map(|_| ())
}

fn prepare(
    camera: &Camera,
    images: &[ImageObservation],
) -> Result<(Vec<PlumbLine>, Vec<Vector3<f64>>)> {
    let mut lines = Vec::new();
    let mut ups = Vec::with_capacity(images.len());
    for (i, img) in images.iter().enumerate() {
        let ctx = || format!("image {:?} (#{})", img.name, i + 1);
        let up = img
            .reading
            .up_in_inclinometer()
            .map_err(|e| Error::invalid(ctx(), format!("reading: {e}")))?;
        ups.push(up);
        for (k, l) in img.lines.iter().enumerate() {
            let lctx = || format!("{} line {}", ctx(), k + 1);
            if l.iter().any(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    lctx(),
                    format!("endpoint is not finite: {l:?}"),
                ));
            }
            let p1 = Vector2::new(l[0], l[1]);
            let p2 = Vector2::new(l[2], l[3]);
            for p in [p1, p2] {
                if !camera.contains(&p, ENDPOINT_MARGIN_PX) {
                    return Err(Error::invalid(
                        lctx(),
                        format!(
                            "endpoint ({}, {}) lies outside the {}x{} image",
                            crate::error::shown(p.x),
                            crate::error::shown(p.y),
                            camera.width,
                            camera.height
                        ),
                    ));
                }
            }
            if (p1 - p2).norm() < MIN_LINE_LENGTH_PX {
                return Err(Error::invalid(
                    lctx(),
                    format!("is shorter than {MIN_LINE_LENGTH_PX} px: {l:?}"),
                ));
            }
            lines.push(PlumbLine::new(camera, i, k, *l));
        }
    }
    Ok((lines, ups))
}

/// Refuses readings that cannot determine `R_ic`: all alike, or varying about one axis only.
fn check_tilt_geometry(ups: &[Vector3<f64>], used: &[bool]) -> Result<()> {
    let mut m = Matrix3::zeros();
    let mut n = 0.0;
    for (g, _) in ups.iter().zip(used).filter(|(_, u)| **u) {
        m += g * g.transpose();
        n += 1.0;
    }
    let mut ev: Vec<f64> = (m / n)
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .copied()
        .collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    let spread = ev[1].max(0.0).sqrt().to_degrees();
    let off_axis = ev[2].max(0.0).sqrt().to_degrees();
    if spread < MIN_TILT_SPREAD_DEG {
        return Err(Error::Degenerate(format!(
            "the inclinometer readings are nearly identical (spread {spread:.3}° < {MIN_TILT_SPREAD_DEG}°), \
             so the rotation about the vertical cannot be found; capture views tilted by a few degrees \
             about both inclinometer axes"
        )));
    }
    if off_axis < MIN_TILT_SPREAD_DEG && n < 3.0 {
        return Err(Error::Degenerate(format!(
            "two views cannot fix the mounting: the readings of any two lie on one tilt line, which \
             leaves two mountings a half-turn apart equally good; capture at least {MIN_VIEWS_TILTED} \
             views (better 6 or more), tilted about both inclinometer axes"
        )));
    }
    if off_axis < MIN_TILT_SPREAD_DEG {
        return Err(Error::Degenerate(format!(
            "the inclinometer readings vary about one axis only (they lie within {off_axis:.3}° of one \
             tilt line), which leaves two mountings a half-turn apart equally good; add views tilted \
             about the other axis"
        )));
    }
    Ok(())
}

/// Calibrates `R_ic` from views of plumb lines and their inclinometer readings (eq. 18): checks,
/// starts, robust Levenberg-Marquardt from each, rejection of lines that are not plumb with a
/// least-squares refit, and the covariance.
pub fn calibrate(
    camera: &Camera,
    images: &[ImageObservation],
    options: &SolverOptions,
) -> Result<Calibration> {
    check_views_distinct(images)?;
    let (lines, ups) = prepare(camera, images)?;
    let per_view = check_counts(&lines, images.len())?;
    let has_lines: Vec<bool> = per_view.iter().map(|&c| c > 0).collect();
    check_tilt_geometry(&ups, &has_lines)?;

    let problem = Problem {
        lines: &lines,
        up: &ups,
    };
    let starts = starting_rotations(&lines, &ups, images.len(), options)?;
    let mut iterations = 0;
    let (start, best) = best_start(&problem, &starts, options, &mut iterations)?;
    let (r_ic, active) = reject_and_refit(&problem, best.r_ic, options, &mut iterations);

    let resid = problem.residuals(&r_ic);
    let used = active.iter().filter(|&&a| a).count();
    if (used as f64) < MIN_INLIER_FRACTION * lines.len() as f64 || used < MIN_TOTAL_LINES {
        return Err(Error::Degenerate(format!(
            "only {used} of {} lines are consistent with any one mounting; most lines are not plumb \
             (check the line selection and the readings' image names)",
            lines.len()
        )));
    }
    let mut used_per_view = vec![0usize; images.len()];
    let mut ssr_per_view = vec![0.0f64; images.len()];
    for (l, (&a, r)) in lines.iter().zip(active.iter().zip(&resid)) {
        if a {
            used_per_view[l.image] += 1;
            ssr_per_view[l.image] += r * r;
        }
    }
    let images_used = used_per_view.iter().filter(|&&c| c > 0).count();
    if images_used < MIN_VIEWS {
        return Err(Error::Degenerate(format!(
            "after rejecting lines that are not plumb only {images_used} view(s) remain; capture more views"
        )));
    }
    let (ssr, sigma2, covariance) = covariance(&problem, &r_ic, &active, used)?;

    let euler = EulerZyx::from_matrix(&r_ic);
    let euler_std = euler_std(&r_ic, &covariance);
    let (nearest_mount, misalignment) = nearest_axis_aligned(&r_ic);
    let rejected = lines
        .iter()
        .zip(active.iter().zip(&resid))
        .filter(|(_, (a, _))| !**a)
        .map(|(l, (_, r))| RejectedLine {
            image: l.image,
            line: l.index,
            residual_px: *r,
        })
        .collect();
    let views = images
        .iter()
        .enumerate()
        .map(|(i, img)| ViewSummary {
            name: img.name.clone(),
            lines: per_view[i],
            used: used_per_view[i],
            rms_px: if used_per_view[i] > 0 {
                (ssr_per_view[i] / used_per_view[i] as f64).sqrt()
            } else {
                0.0
            },
        })
        .collect();
    Ok(Calibration {
        r_ic,
        covariance_rad2: covariance,
        euler,
        euler_std,
        sigma_px: sigma2.sqrt(),
        residual_rms_px: (ssr / used as f64).sqrt(),
        images_total: images.len(),
        images_used,
        lines_total: lines.len(),
        lines_used: used,
        rejected,
        views,
        nearest_mount,
        misalignment,
        start,
        iterations,
    })
}

/// Lines per view; refuses fewer than [`MIN_VIEWS`] views with lines or [`MIN_TOTAL_LINES`] lines.
fn check_counts(lines: &[PlumbLine], views: usize) -> Result<Vec<usize>> {
    let mut per_view = vec![0usize; views];
    for l in lines {
        per_view[l.image] += 1;
    }
    let views_with_lines = per_view.iter().filter(|&&c| c > 0).count();
    if views_with_lines < MIN_VIEWS {
        return Err(Error::Degenerate(format!(
            "only {views_with_lines} of {views} view(s) have plumb lines; capture at least {MIN_VIEWS_TILTED} (better 6 or \
             more) views at different tilts, each showing two or more plumb lines"
        )));
    }
    if lines.len() < MIN_TOTAL_LINES {
        return Err(Error::Degenerate(format!(
            "only {} plumb line(s) in all views; at least {MIN_TOTAL_LINES} are needed (aim for 10 per view, \
             long and spread across the image)",
            lines.len()
        )));
    }
    Ok(per_view)
}

/// The starts: vanishing directions + Wahba (both signs), and the user's hint.
fn starting_rotations(
    lines: &[PlumbLine],
    ups: &[Vector3<f64>],
    views: usize,
    options: &SolverOptions,
) -> Result<Vec<(Start, Matrix3<f64>)>> {
    let mut starts: Vec<(Start, Matrix3<f64>)> = Vec::new();
    let mut by_view: Vec<Vec<&PlumbLine>> = vec![Vec::new(); views];
    for l in lines {
        by_view[l.image].push(l);
    }
    let vps: Vec<_> = ups
        .iter()
        .zip(&by_view)
        .filter_map(|(g, view)| {
            vertical_vanishing_direction(view, options.vanishing_inlier_px).map(|vp| (*g, vp))
        })
        .collect();
    if vps.len() >= MIN_VIEWS {
        let reference = vps
            .iter()
            .max_by_key(|(_, vp)| vp.inliers)
            .map(|(_, vp)| vp.direction)
            .unwrap_or_else(Vector3::z);
        let pairs: Vec<_> = vps
            .iter()
            .map(|(g, vp)| {
                let v = if vp.direction.dot(&reference) < 0.0 {
                    -vp.direction
                } else {
                    vp.direction
                };
                (*g, v, vp.inliers as f64)
            })
            .collect();
        starts.push((Start::Wahba, wahba(&pairs)));
        let flipped: Vec<_> = pairs.iter().map(|(g, v, w)| (*g, -v, *w)).collect();
        starts.push((Start::WahbaFlipped, wahba(&flipped)));
        let mean_up: Vector3<f64> = pairs.iter().map(|(g, _, _)| g).sum();
        if mean_up.norm() > 0.0 {
            let axis = mean_up.normalize();
            let step = std::f64::consts::TAU / (TURNED_STARTS + 1) as f64;
            let closed = [starts[0].1, starts[1].1];
            for k in 1..=TURNED_STARTS {
                let turn = so3_exp(&(axis * (step * k as f64)));
                for r in closed {
                    starts.push((Start::WahbaTurned, turn * r));
                }
            }
        }
    }
    if let Some(hint) = options.initial {
        if hint.iter().any(|v| !v.is_finite()) || hint.determinant() <= 0.1 {
            return Err(Error::invalid(
                "initial rotation",
                "must be a finite rotation matrix (determinant +1)",
            ));
        }
        starts.push((Start::Hint, orthonormalize(&hint)));
    }
    if starts.is_empty() {
        return Err(Error::Degenerate(format!(
            "fewer than {MIN_VIEWS} views have two or more plumb lines, so no starting rotation can be \
             found; capture views with at least two plumb lines each (or give an initial rotation)"
        )));
    }
    Ok(starts)
}

/// Screens every start briefly, finishes the best, and finishes any other that might rival it: two
/// distinct rotations with similar costs are refused as ambiguous, never silently chosen.
fn best_start(
    problem: &Problem<'_>,
    starts: &[(Start, Matrix3<f64>)],
    options: &SolverOptions,
    iterations: &mut usize,
) -> Result<(Start, lm::LmOutcome)> {
    let loss = if options.robust {
        Loss::Cauchy(options.cauchy_scale_px)
    } else {
        Loss::Squared
    };
    let mut runs: Vec<(Start, lm::LmOutcome)> = starts
        .iter()
        .map(|(s, r0)| {
            let out = levenberg_marquardt(problem, r0, None, loss, SCREEN_ITERATIONS);
            *iterations += out.iterations;
            (*s, out)
        })
        .collect();
    runs.sort_by(|a, b| a.1.cost.total_cmp(&b.1.cost));
    let finish = |out: &lm::LmOutcome, iterations: &mut usize| -> lm::LmOutcome {
        if out.converged {
            return *out;
        }
        let more = levenberg_marquardt(problem, &out.r_ic, None, loss, options.max_iterations);
        *iterations += more.iterations;
        more
    };
    let (start, screened) = runs[0];
    let best = finish(&screened, iterations);
    let tiny = 1e-12 * problem.lines.len() as f64;
    for (rival, screened) in &runs[1..] {
        if screened.cost > SCREEN_DISMISS_RATIO * best.cost + tiny {
            continue;
        }
        let other = finish(screened, iterations);
        let apart = rotation_angle_between(&other.r_ic, &best.r_ic).to_degrees();
        // A turned start's basin rivals the best only at nearly its cost: two dozen starts find
        // more basins, and with a quarter of the lines wrong a half-turn twin came within 1.9x.
        let ratio = match (start, rival) {
            (Start::WahbaTurned, _) | (_, Start::WahbaTurned) => AMBIGUITY_TURNED_COST_RATIO,
            _ => AMBIGUITY_COST_RATIO,
        };
        if apart > AMBIGUITY_MIN_ANGLE_DEG && other.cost <= ratio * best.cost + tiny {
            // The tilts' spread was checked before: what is left is the lines' weight.
            return Err(Error::Degenerate(format!(
                "two mountings {apart:.1}° apart explain the lines equally well ({} lines in {} \
                 views: too few or too short to tell them apart, or the views tilted alike); add \
                 views tilted about both inclinometer axes, with long plumb lines",
                problem.lines.len(),
                problem.up.len()
            )));
        }
    }
    Ok((start, best))
}

/// Rejects lines beyond `outlier_sigmas` robust standard deviations and refits the rest by plain
/// least squares (robust mode), or refits every line (plain mode). Returns `R_ic` and the lines used.
fn reject_and_refit(
    problem: &Problem<'_>,
    mut r_ic: Matrix3<f64>,
    options: &SolverOptions,
    iterations: &mut usize,
) -> (Matrix3<f64>, Vec<bool>) {
    let mut active = vec![true; problem.lines.len()];
    if options.robust {
        let resid = problem.residuals(&r_ic);
        let mut abs: Vec<f64> = resid.iter().map(|r| r.abs()).collect();
        abs.sort_by(f64::total_cmp);
        let mut sigma = MAD_TO_SIGMA * abs[abs.len() / 2];
        for _ in 0..REJECTION_ROUNDS {
            let resid = problem.residuals(&r_ic);
            let threshold = (options.outlier_sigmas * sigma).max(options.outlier_floor_px);
            let next: Vec<bool> = resid.iter().map(|r| r.abs() <= threshold).collect();
            let used = next.iter().filter(|&&a| a).count();
            if used <= 3 {
                break;
            }
            let changed = next != active;
            active = next;
            let out = levenberg_marquardt(
                problem,
                &r_ic,
                Some(&active),
                Loss::Squared,
                options.max_iterations,
            );
            *iterations += out.iterations;
            r_ic = out.r_ic;
            sigma = (out.cost / (used as f64 - 3.0)).sqrt();
            if !changed {
                break;
            }
        }
    } else {
        let out = levenberg_marquardt(problem, &r_ic, None, Loss::Squared, options.max_iterations);
        *iterations += out.iterations;
        r_ic = out.r_ic;
    }
    (r_ic, active)
}

/// The covariance of the right perturbation, `sigma^2 (J^T J)^-1` with `sigma^2 = SSR / (used - 3)`;
/// returns SSR, `sigma^2` and the covariance. Refuses a solution whose worst axis is known only to
/// [`MAX_STD_DEG`].
fn covariance(
    problem: &Problem<'_>,
    r_ic: &Matrix3<f64>,
    active: &[bool],
    used: usize,
) -> Result<(f64, f64, Matrix3<f64>)> {
    let (ssr, normal, _) = problem.linearize(r_ic, Some(active), Loss::Squared);
    let dof = used as f64 - 3.0;
    let sigma2 = ssr / dof;
    let Some(normal_inv) = normal.try_inverse() else {
        return Err(Error::Degenerate(
            "the lines do not constrain all three rotation angles; capture more views at different tilts"
                .into(),
        ));
    };
    let covariance = normal_inv * sigma2;
    let worst_std = covariance
        .symmetric_eigen()
        .eigenvalues
        .max()
        .max(0.0)
        .sqrt()
        .to_degrees();
    if worst_std > MAX_STD_DEG {
        return Err(Error::Degenerate(format!(
            "the data fix R_ic only to ±{worst_std:.1}° about its worst axis; capture views tilted further \
             about both axes, with more and longer plumb lines"
        )));
    }
    Ok((ssr, sigma2, covariance))
}

/// First-order standard deviations of the Z-Y-X Euler angles of `r exp([delta]x)`, `delta ~ N(0, C)`.
fn euler_std(r: &Matrix3<f64>, covariance: &Matrix3<f64>) -> Vector3<f64> {
    const STEP: f64 = 1e-7;
    let mut jac = Matrix3::zeros();
    for k in 0..3 {
        let mut d = Vector3::zeros();
        d[k] = STEP;
        let plus = EulerZyx::from_matrix(&(r * so3_exp(&d))).as_vector();
        let minus = EulerZyx::from_matrix(&(r * so3_exp(&-d))).as_vector();
        let mut col = (plus - minus) / (2.0 * STEP);
        // Angles wrap at ±pi; a difference across the cut is small, not 2 pi.
        for v in col.iter_mut() {
            if v.abs() > 1.0 / STEP {
                *v -= (2.0 * std::f64::consts::PI / (2.0 * STEP)).copysign(*v);
            }
        }
        jac.set_column(k, &col);
    }
    (jac * covariance * jac.transpose())
        .diagonal()
        .map(|v| v.max(0.0).sqrt())
}
