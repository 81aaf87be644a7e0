//! The lens models `calibrate-camera` fits, each as the parameter vector that Zhang's refinement
//! ([`super::zhang`]) adjusts beside `fx, fy, cx, cy` and the poses:
//!
//! * `division`: the paper's one-parameter division model (eq. 21), `[lambda]` (the default);
//! * `radtan`: OpenCV's standard radial-tangential model with five coefficients, `[k1, k2, p1, p2,
//!   k3]` (what `cv::calibrateCamera` fits by default);
//! * `radtan8`: OpenCV's rational model, `[k1, k2, p1, p2, k3, k4, k5, k6]`
//!   (`CALIB_RATIONAL_MODEL`);
//! * `equidistant`: the equidistant fisheye model (Kannala-Brandt, `cv::fisheye`), `[k1, k2, k3, k4]`.
//!
//! Each model names its coefficients (for the standard deviations in the camera file) and gives the
//! start of the refinement: no distortion, except for the equidistant model, which starts at the
//! coefficients that make it the pinhole of Zhang's closed form ([`EQUIDISTANT_PINHOLE`]).

use std::str::FromStr;

use crate::error::{Error, Result};
use crate::geometry::Distortion;

/// The equidistant coefficients of the pinhole: `tan(theta) = theta (1 + theta^2/3 + 2 theta^4/15 +
/// 17 theta^6/315 + 62 theta^8/2835 + ...)`, the Taylor series of the tangent, so that the refinement
/// starts where Zhang's closed form (a pinhole) left it (within 0.2% of the radius up to 45 degrees
/// off the axis).
pub const EQUIDISTANT_PINHOLE: [f64; 4] = [1.0 / 3.0, 2.0 / 15.0, 17.0 / 315.0, 62.0 / 2835.0];

/// A lens model that `calibrate-camera` fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LensModel {
    /// The paper's one-parameter division model (eq. 21).
    #[default]
    Division,
    /// OpenCV's radial-tangential model, five coefficients `[k1, k2, p1, p2, k3]`.
    RadTan,
    /// OpenCV's rational radial-tangential model, eight coefficients `[k1, k2, p1, p2, k3, k4, k5,
    /// k6]`.
    RadTan8,
    /// The equidistant fisheye model, `[k1, k2, k3, k4]`.
    Equidistant,
}

impl LensModel {
    /// Every model, in the order the tool lists them.
    pub const ALL: [LensModel; 4] = [
        LensModel::Division,
        LensModel::RadTan,
        LensModel::RadTan8,
        LensModel::Equidistant,
    ];

    /// The name `--model` takes.
    pub fn name(&self) -> &'static str {
        match self {
            LensModel::Division => "division",
            LensModel::RadTan => "radtan",
            LensModel::RadTan8 => "radtan8",
            LensModel::Equidistant => "equidistant",
        }
    }

    /// The names of the model's coefficients, in the order of its parameter vector (OpenCV's order
    /// for radtan).
    pub fn coefficient_names(&self) -> &'static [&'static str] {
        match self {
            LensModel::Division => &["lambda"],
            LensModel::RadTan => &["k1", "k2", "p1", "p2", "k3"],
            LensModel::RadTan8 => &["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
            LensModel::Equidistant => &["k1", "k2", "k3", "k4"],
        }
    }

    /// How many coefficients the model has.
    pub fn len(&self) -> usize {
        self.coefficient_names().len()
    }

    /// Always false: every model has at least one coefficient (for clippy's `len_without_is_empty`).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// A description for the camera file's `method`.
    pub fn description(&self) -> &'static str {
        match self {
            LensModel::Division => "one-parameter division model",
            LensModel::RadTan => "OpenCV radial-tangential model (k1, k2, p1, p2, k3)",
            LensModel::RadTan8 => {
                "OpenCV rational radial-tangential model (k1, k2, p1, p2, k3, k4, k5, k6)"
            }
            LensModel::Equidistant => "equidistant fisheye model (k1, k2, k3, k4)",
        }
    }

    /// The coefficients the refinement starts from (see the module documentation).
    pub fn start(&self) -> Vec<f64> {
        match self {
            LensModel::Equidistant => EQUIDISTANT_PINHOLE.to_vec(),
            _ => vec![0.0; self.len()],
        }
    }

    /// The distortion of the given coefficients (`c` holds [`LensModel::len`] numbers; missing ones
    /// are 0).
    pub fn distortion(&self, c: &[f64]) -> Distortion {
        let at = |i: usize| c.get(i).copied().unwrap_or(0.0);
        match self {
            LensModel::Division => Distortion::Division { lambda: at(0) },
            LensModel::RadTan | LensModel::RadTan8 => {
                let mut coefficients = [0.0; 8];
                for (i, v) in coefficients.iter_mut().enumerate().take(self.len()) {
                    *v = at(i);
                }
                Distortion::RadTan {
                    coefficients,
                    count: self.len() as u8,
                }
            }
            LensModel::Equidistant => Distortion::Equidistant {
                coefficients: [at(0), at(1), at(2), at(3)],
            },
        }
    }
}

impl std::fmt::Display for LensModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LensModel {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let wanted = s.to_ascii_lowercase();
        LensModel::ALL
            .into_iter()
            .find(|m| m.name() == wanted)
            .ok_or_else(|| {
                let names: Vec<&str> = LensModel::ALL.iter().map(LensModel::name).collect();
                Error::setting(
                    "model",
                    format!(
                        "lens model {s:?} is not one of {} (radtan: OpenCV's k1, k2, p1, p2, k3; \
                         radtan8: its rational model; equidistant: the fisheye model)",
                        names.join(", ")
                    ),
                )
            })
    }
}
