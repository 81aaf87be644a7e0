//! # plumbline
//!
//! Calibrates the mounting rotation `R_ic` between a camera and a two-axis inclinometer from photos of
//! plumb lines and the inclinometer's readings, and levels tilted frames (Kong et al., Sensors 2018).
//!
//! Rooms (see `README.md`, "Architecture"), each depending only on rooms listed after it:
//! * application code, feature `app` (not what an embedder links, so named here without links,
//!   which a build without it could not resolve): `demo`, `experiments` (the paper's section 5 with
//!   plots), `render` (ray-traced scenes with known truth);
//! * jobs: [`correct`] (the [`correct::Corrector`], batches), [`detect`] (plumb-line detection and its
//!   file jobs), [`intrinsics`] (chessboard calibration, OpenCV import);
//! * the backend door: [`backend`] (one function opens the GPU or the CPU twins, with the reason for a
//!   fallback as a value); [`gpu`] (feature `gpu`: the headless context, bind-group layouts, error scopes);
//! * engines: [`warp`] (the fused undistortion + homography warp, CPU twin and GPU kernel, canvases,
//!   tiling), [`filter`] (Gaussian blur);
//! * the solver: [`solve`] (eq. 18: starts, robust Levenberg-Marquardt on SO(3), covariance);
//! * the edge: [`io`] (the contract's files, atomic writes), [`image`] (frames, decoding with limits);
//! * the ground: [`geometry`] (camera, division distortion, inclinometer, levelling `H_12`),
//!   [`synth`] (seeded synthetic rigs with known truth), [`error`].
//!
//! Features: `gpu` (wgpu kernels), `app` (the modules above marked so, with plotters), `cli` (the
//! `plumbline` binary: clap, anyhow). The default build has all three; an embedder's is
//! `default-features = false, features = ["gpu"]`, and without `gpu` every kernel runs on its CPU twin.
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

#![cfg_attr(
    not(test),
    warn(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod backend;
pub mod correct;
#[cfg(feature = "app")]
pub mod demo;
pub mod detect;
pub mod error;
#[cfg(feature = "app")]
pub mod experiments;
pub mod filter;
pub mod geometry;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod image;
pub mod intrinsics;
pub mod io;
pub mod pipeline;
#[cfg(feature = "app")]
pub mod render;
pub mod solve;
pub mod synth;
pub mod video;
pub mod warp;
pub mod watch;

pub use backend::{Backend, BackendChoice};
pub use error::{Error, Result};
