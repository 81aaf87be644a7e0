//! The camera file: `{"width", "height", "fx", "fy", "cx", "cy", "distortion": {"model": "none"} |
//! {"model": "division", "lambda"}}`.

use std::path::Path;

use serde_json::json;

use super::json::{parse_json, Node};
use super::{json_text, read_text, write_atomic};
use crate::error::Result;
use crate::geometry::{Camera, Distortion};

/// Parses and validates a camera from JSON text; `file` names it in errors.
pub fn camera_from_str(text: &str, file: &Path) -> Result<Camera> {
    let value = parse_json(text, file)?;
    let root = Node::root(&value, file);
    let distortion = match root.opt_field("distortion")? {
        None => Distortion::None,
        Some(d) => {
            let model = d.field("model")?;
            match model.str()? {
                "none" => Distortion::None,
                "division" => Distortion::Division {
                    lambda: d.field("lambda")?.f64()?,
                },
                other => {
                    return Err(model.error(format!(
                        "unknown distortion model {other:?} (expected \"none\" or \"division\")"
                    )))
                }
            }
        }
    };
    let camera = Camera {
        width: root.field("width")?.u32()?,
        height: root.field("height")?.u32()?,
        fx: root.field("fx")?.f64()?,
        fy: root.field("fy")?.f64()?,
        cx: root.field("cx")?.f64()?,
        cy: root.field("cy")?.f64()?,
        distortion,
    };
    camera.validate(&file.display().to_string())?;
    Ok(camera)
}

/// Reads a camera file.
pub fn read_camera(path: &Path) -> Result<Camera> {
    camera_from_str(&read_text(path)?, path)
}

/// The camera as the contract's JSON.
pub fn camera_to_json(camera: &Camera) -> serde_json::Value {
    let distortion = match camera.distortion {
        Distortion::None => json!({"model": "none"}),
        Distortion::Division { lambda } => json!({"model": "division", "lambda": lambda}),
    };
    json!({
        "width": camera.width,
        "height": camera.height,
        "fx": camera.fx,
        "fy": camera.fy,
        "cx": camera.cx,
        "cy": camera.cy,
        "distortion": distortion,
    })
}

/// Writes a camera file atomically.
pub fn write_camera(path: &Path, camera: &Camera) -> Result<()> {
    write_atomic(path, &json_text(&camera_to_json(camera)))
}
