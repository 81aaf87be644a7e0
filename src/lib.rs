//! # plumbline
//!
//! Calibrates the mounting rotation `R_ic` between a camera and a two-axis inclinometer from photos of
//! plumb lines and the inclinometer's readings, and levels tilted frames (Kong et al., Sensors 2018).
//!
//! Rooms, from the edge inward (see `README.md`, "Architecture"):
//! * [`io`]: the contract's files (camera, observations, calibration JSON; readings CSV), atomic writes;
//! * [`solve`]: the plumb-line solver for eq. (18): automatic start, robust Levenberg-Marquardt on
//!   SO(3), covariance and Euler angles;
//! * [`geometry`]: camera and division distortion, inclinometer rotation and readings, levelling
//!   rotation and homography `H_12`;
//! * [`synth`]: seeded synthetic rigs and plumb-line views with known truth.
//!
//! ```
//! use plumbline::{geometry::level, solve::{calibrate, SolverOptions}, synth};
//! let camera = synth::system1_camera(true);
//! let truth = synth::system1_r_ic();
//! let (views, _) = synth::synthetic_observations(
//!     &camera, &truth, &synth::system1_readings(), &synth::SceneOptions::default(), 1).unwrap();
//! let cal = calibrate(&camera, &views, &SolverOptions::default()).unwrap();
//! let err = plumbline::geometry::rotation::rotation_angle_between(&cal.r_ic, &truth);
//! assert!(err.to_degrees() < 0.5);
//! let h = level(&camera, &cal.r_ic, &views[0].reading, None, None).unwrap().h12;
//! assert!(h.determinant().abs() > 0.0);
//! ```

pub mod correct;
pub mod demo;
pub mod detect;
pub mod error;
pub mod experiments;
pub mod filter;
pub mod geometry;
pub mod gpu;
pub mod image;
pub mod intrinsics;
pub mod io;
pub mod render;
pub mod solve;
pub mod synth;
pub mod warp;

pub use error::{Error, Result};
