//! The calibration file: `R_ic` (3x3 row-major), `covariance_rad2` of the right perturbation
//! (`R_true = R_est exp([delta]x)`), and the figures a user needs to judge it.

use std::path::Path;

use serde_json::json;

use super::json::{matrix_json, parse_json, Node};
use super::{json_text, read_text, write_atomic};
use crate::error::Result;
use crate::geometry::rotation::{orthonormalize, rotation_defect};
use crate::solve::{Calibration, ImageObservation, Start};

/// Largest deviation from orthonormality accepted in a stored `R_ic` (4-digit prints pass).
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// What `correct` and other readers need from a calibration file. Only `R_ic` is required: a
/// calibration made by another tool may hold just that.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredCalibration {
    /// Camera -> inclinometer rotation, re-orthonormalised.
    pub r_ic: nalgebra::Matrix3<f64>,
    /// Covariance of `delta`, rad^2, when the file has one.
    pub covariance_rad2: Option<nalgebra::Matrix3<f64>>,
}

/// The calibration as JSON; `images` gives the view names for the rejected-line list.
pub fn calibration_to_json(cal: &Calibration, images: &[ImageObservation]) -> serde_json::Value {
    let e = cal.euler;
    let s = cal.euler_std;
    let std = cal.rotation_std();
    let name = |i: usize| images.get(i).map(|v| v.name.clone()).unwrap_or_default();
    json!({
        "R_ic": matrix_json(&cal.r_ic),
        "covariance_rad2": matrix_json(&cal.covariance_rad2),
        "rotation_std_deg": [std.x.to_degrees(), std.y.to_degrees(), std.z.to_degrees()],
        "euler_convention": "ZYX intrinsic, degrees: R_ic = Rz(yaw) Ry(pitch) Rx(roll) about the inclinometer axes",
        "euler_deg": {"yaw": e.yaw.to_degrees(), "pitch": e.pitch.to_degrees(), "roll": e.roll.to_degrees()},
        "euler_std_deg": {"yaw": s.x.to_degrees(), "pitch": s.y.to_degrees(), "roll": s.z.to_degrees()},
        "nearest_axis_aligned_mount": matrix_json(&cal.nearest_mount),
        "misalignment_deg": cal.misalignment.to_degrees(),
        "residual_rms_px": cal.residual_rms_px,
        "sigma_px": cal.sigma_px,
        "images_total": cal.images_total,
        "images_used": cal.images_used,
        "lines_total": cal.lines_total,
        "lines_used": cal.lines_used,
        "lines_rejected": cal.rejected.len(),
        "rejected_lines": cal.rejected.iter().map(|r| json!({
            "image": name(r.image), "line": r.line, "residual_px": r.residual_px,
        })).collect::<Vec<_>>(),
        "views": cal.views.iter().map(|v| json!({
            "name": v.name, "lines": v.lines, "used": v.used, "rms_px": v.rms_px,
        })).collect::<Vec<_>>(),
        "solver": {
            "start": match cal.start { Start::Wahba => "wahba", Start::WahbaFlipped => "wahba-flipped", Start::WahbaTurned => "wahba-turned", Start::Hint => "hint" },
            "iterations": cal.iterations,
        },
    })
}

/// Writes a calibration file atomically.
pub fn write_calibration(
    path: &Path,
    cal: &Calibration,
    images: &[ImageObservation],
) -> Result<()> {
    write_atomic(path, &json_text(&calibration_to_json(cal, images)))
}

/// Reads a calibration file: `R_ic` must be a rotation (to [`ROTATION_TOLERANCE`]); a
/// `covariance_rad2`, when present, must be a symmetric matrix with a non-negative diagonal; every
/// other key is ignored.
pub fn read_calibration(path: &Path) -> Result<StoredCalibration> {
    calibration_from_str(&read_text(path)?, path)
}

/// Parses a calibration from JSON text; `file` names it in errors.
pub fn calibration_from_str(text: &str, file: &Path) -> Result<StoredCalibration> {
    let value = parse_json(text, file)?;
    let root = Node::root(&value, file);
    let r_node = root.field("R_ic")?;
    let r = r_node.matrix3()?;
    if let Some((err, det)) = rotation_defect(&r, ROTATION_TOLERANCE) {
        return Err(r_node.error(format!(
            "is not a rotation matrix (|R^T R - I| = {err:.2e}, det = {det:.4})"
        )));
    }
    let covariance_rad2 = match root.opt_field("covariance_rad2")? {
        Some(node) => Some(covariance(&node)?),
        None => None,
    };
    Ok(StoredCalibration {
        r_ic: orthonormalize(&r),
        covariance_rad2,
    })
}

/// Relative asymmetry above which a stored covariance is refused.
const COVARIANCE_ASYMMETRY: f64 = 1e-9;

/// A stored covariance: symmetric (to [`COVARIANCE_ASYMMETRY`]) with a non-negative diagonal.
fn covariance(node: &Node<'_>) -> Result<nalgebra::Matrix3<f64>> {
    let c = node.matrix3()?;
    let asym = (c - c.transpose()).norm();
    if c.diagonal().iter().any(|v| *v < 0.0) || asym > COVARIANCE_ASYMMETRY * c.norm().max(1e-300) {
        return Err(node.error("must be a symmetric matrix with a non-negative diagonal"));
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_calibration_from_another_tool_needs_only_r_ic() {
        let file = Path::new("other-tool.json");
        let c = calibration_from_str(r#"{"R_ic": [[1,0,0],[0,0,1],[0,-1,0]]}"#, file)
            .expect("R_ic only");
        assert!((c.r_ic[(1, 2)] - 1.0).abs() < 1e-12, "{}", c.r_ic);
        assert!(c.covariance_rad2.is_none());
        let c = calibration_from_str(
            r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]], "covariance_rad2": null, "tool": "x"}"#,
            file,
        )
        .expect("null covariance, unknown keys");
        assert!(c.covariance_rad2.is_none());
        let c = calibration_from_str(
            r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]], "covariance_rad2": [[1e-8,0,0],[0,1e-8,0],[0,0,1e-8]]}"#,
            file,
        )
        .expect("with covariance");
        assert_eq!(c.covariance_rad2.map(|m| m[(0, 0)]), Some(1e-8));
    }

    #[test]
    fn a_present_covariance_is_still_checked_and_r_ic_is_still_required() {
        let file = Path::new("cal.json");
        let e = calibration_from_str(
            r#"{"R_ic": [[1,0,0],[0,1,0],[0,0,1]], "covariance_rad2": [[-1,0,0],[0,0,0],[0,0,0]]}"#,
            file,
        )
        .expect_err("negative variance");
        assert!(e.to_string().contains("covariance_rad2"), "{e}");
        let e = calibration_from_str(r#"{"covariance_rad2": [[0,0,0],[0,0,0],[0,0,0]]}"#, file)
            .expect_err("no R_ic");
        assert!(e.to_string().contains("R_ic"), "{e}");
    }
}
