//! Levenberg-Marquardt on SO(3) for eq. (18), with an optional robust (Cauchy) loss.
//!
//! The rotation is updated on the right, `R <- R exp([delta]x)`, so every step is a proper rotation and
//! the constraint `R^T R = I` of eq. (18) holds by construction. Robust losses enter by iteratively
//! reweighted least squares: each iteration weights a residual by `rho'(r^2)`.

use nalgebra::{Matrix3, Vector3};

use super::residual::PlumbLine;
use crate::geometry::rotation::{orthonormalize, so3_exp};

/// Initial (dimensionless) Marquardt damping.
const INITIAL_DAMPING: f64 = 1e-3;
/// Smallest damping kept after successful steps.
const MIN_DAMPING: f64 = 1e-12;
/// Damping beyond which the solver gives up improving (the step is then ~zero).
const MAX_DAMPING: f64 = 1e12;
/// Floor on each diagonal entry, relative to the largest, so damping acts on flat directions too.
const DIAGONAL_FLOOR: f64 = 1e-12;
/// Step norm (radians) below which the solve has converged.
const STEP_TOLERANCE: f64 = 1e-13;
/// Predicted relative cost decrease below which the solve has converged.
const COST_TOLERANCE: f64 = 1e-12;

/// The loss applied to each weighted residual (in pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    /// Plain least squares: `r^2`.
    Squared,
    /// Cauchy: `c^2 ln(1 + r^2 / c^2)`, `c` in pixels.
    Cauchy(f64),
}

impl Loss {
    fn rho(&self, r2: f64) -> f64 {
        match *self {
            Loss::Squared => r2,
            Loss::Cauchy(c) => c * c * (r2 / (c * c)).ln_1p(),
        }
    }

    fn weight(&self, r2: f64) -> f64 {
        match *self {
            Loss::Squared => 1.0,
            Loss::Cauchy(c) => 1.0 / (1.0 + r2 / (c * c)),
        }
    }
}

/// The lines of a calibration and each view's inclinometer up vector.
pub struct Problem<'a> {
    /// All lines.
    pub lines: &'a [PlumbLine],
    /// Up vector `g_i = R_i^T e_z` per image, inclinometer frame.
    pub up: &'a [Vector3<f64>],
}

impl Problem<'_> {
    /// Weighted residuals (pixels) of all lines, in order.
    pub fn residuals(&self, r_ic: &Matrix3<f64>) -> Vec<f64> {
        let ups = self.camera_ups(r_ic);
        self.lines
            .iter()
            .map(|l| l.weighted_residual(&ups[l.image]))
            .collect()
    }

    /// `h_i = R_ic^T g_i` per image.
    pub fn camera_ups(&self, r_ic: &Matrix3<f64>) -> Vec<Vector3<f64>> {
        let rt = r_ic.transpose();
        self.up.iter().map(|g| rt * g).collect()
    }

    /// Robust cost, normal matrix `J^T W J` and gradient `J^T W r` over the active lines.
    pub fn linearize(
        &self,
        r_ic: &Matrix3<f64>,
        active: Option<&[bool]>,
        loss: Loss,
    ) -> (f64, Matrix3<f64>, Vector3<f64>) {
        let ups = self.camera_ups(r_ic);
        let mut cost = 0.0;
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        for (k, l) in self.lines.iter().enumerate() {
            if active.is_some_and(|a| !a[k]) {
                continue;
            }
            let (r, j) = l.weighted_with_jacobian(&ups[l.image]);
            let r2 = r * r;
            cost += loss.rho(r2);
            let w = loss.weight(r2);
            h += w * j * j.transpose();
            g += w * r * j;
        }
        (cost, h, g)
    }

    /// Robust cost only.
    pub fn cost(&self, r_ic: &Matrix3<f64>, active: Option<&[bool]>, loss: Loss) -> f64 {
        let ups = self.camera_ups(r_ic);
        self.lines
            .iter()
            .enumerate()
            .filter(|(k, _)| active.is_none_or(|a| a[*k]))
            .map(|(_, l)| loss.rho(l.weighted_residual(&ups[l.image]).powi(2)))
            .sum()
    }
}

/// Result of one Levenberg-Marquardt run.
#[derive(Debug, Clone, Copy)]
pub struct LmOutcome {
    /// The rotation reached.
    pub r_ic: Matrix3<f64>,
    /// Its robust cost.
    pub cost: f64,
    /// Iterations taken.
    pub iterations: usize,
    /// Whether a convergence test (rather than the iteration limit) ended the run.
    pub converged: bool,
}

/// Minimises the robust cost from `r0` (Marquardt's scaled damping, dimensionless `mu`).
pub fn levenberg_marquardt(
    problem: &Problem<'_>,
    r0: &Matrix3<f64>,
    active: Option<&[bool]>,
    loss: Loss,
    max_iterations: usize,
) -> LmOutcome {
    let mut r = orthonormalize(r0);
    let (mut cost, mut h, mut g) = problem.linearize(&r, active, loss);
    let mut mu = INITIAL_DAMPING;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let scale = h.diagonal().max().max(1e-300);
        let mut a = h;
        for k in 0..3 {
            a[(k, k)] += mu * (h[(k, k)] + DIAGONAL_FLOOR * scale);
        }
        let Some(step) = a.cholesky().map(|c| c.solve(&(-g))) else {
            converged = true; // no curvature at all: nothing to improve
            break;
        };
        // Decrease the local quadratic model predicts for this step.
        let predicted = -(g.dot(&step)) - 0.5 * (step.transpose() * h * step)[(0, 0)];
        if step.norm() < STEP_TOLERANCE || predicted <= COST_TOLERANCE * cost {
            converged = true;
            break;
        }
        let candidate = orthonormalize(&(r * so3_exp(&step)));
        let new_cost = problem.cost(&candidate, active, loss);
        if new_cost < cost {
            r = candidate;
            (cost, h, g) = problem.linearize(&r, active, loss);
            mu = (mu / 3.0).max(MIN_DAMPING);
        } else {
            mu *= 4.0;
            if mu > MAX_DAMPING {
                converged = true;
                break;
            }
        }
    }
    LmOutcome {
        r_ic: r,
        cost,
        iterations,
        converged,
    }
}
