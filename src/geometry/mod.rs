//! The paper's geometry: camera and distortion (eqs. 9, 21), inclinometer rotation and readings
//! (eqs. 2-6), levelling rotation and homography (eqs. 7-13), and SO(3) helpers.

pub mod camera;
pub mod inclinometer;
pub mod lens;
pub mod levelling;
pub mod rotation;

pub use camera::{Camera, Distortion};
pub use inclinometer::{inclinometer_rotation, parse_angle_deg, Reading};
pub use levelling::{level, levelling_rotation, Levelling};
