//! The camera file: `{"width", "height", "fx", "fy", "cx", "cy", "distortion": D}` where `D` is
//! `{"model": "none"}`, `{"model": "division", "lambda": l}`, `{"model": "radtan", "coefficients":
//! [k1, k2, p1, p2]}` (or with `k3`, or all eight `[k1, k2, p1, p2, k3, k4, k5, k6]`: OpenCV's
//! standard and rational models) or `{"model": "equidistant", "coefficients": [k1, k2, k3, k4]}`
//! (OpenCV's fisheye model). A missing `distortion` is `none`.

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
            let name = model.str()?;
            refuse_foreign_key(&d, name, "lambda", &["division"])?;
            refuse_foreign_key(&d, name, "coefficients", &["radtan", "equidistant"])?;
            match name {
                "none" => Distortion::None,
                "division" => Distortion::Division {
                    lambda: d.field("lambda")?.f64()?,
                },
                name @ ("radtan" | "equidistant") => {
                    let list = d.field("coefficients")?;
                    let items = list.items()?;
                    let values = items
                        .iter()
                        .map(|n| n.f64())
                        .collect::<Result<Vec<f64>>>()?;
                    if name == "radtan" {
                        Distortion::radtan(&values).map_err(|_| {
                            list.error(format!(
                                "the radtan model takes 4, 5 or 8 coefficients ([k1, k2, p1, p2, k3, \
                                 k4, k5, k6]), got {}",
                                values.len()
                            ))
                        })?
                    } else {
                        let coefficients: [f64; 4] = values.as_slice().try_into().map_err(|_| {
                            list.error(format!(
                                "the equidistant model takes 4 coefficients ([k1, k2, k3, k4]), got {}",
                                values.len()
                            ))
                        })?;
                        Distortion::Equidistant { coefficients }
                    }
                }
                other => {
                    return Err(model.error(format!(
                        "unknown distortion model {} (expected \"none\", \"division\", \
                         \"radtan\" or \"equidistant\")",
                        crate::error::quoted(other)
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

/// The distortion models a camera file names (an unknown one is refused by its own message).
const KNOWN_MODELS: [&str; 4] = ["none", "division", "radtan", "equidistant"];

/// Refuses a distortion key that the named model does not read (`coefficients` beside `"model":
/// "none"`, `lambda` beside `"radtan"`), unless its values are all zero: read silently, such a key
/// would level the frames with a lens other than the one the file describes.
fn refuse_foreign_key(distortion: &Node, model: &str, key: &str, readers: &[&str]) -> Result<()> {
    if readers.contains(&model) || !KNOWN_MODELS.contains(&model) {
        return Ok(());
    }
    let Some(node) = distortion.opt_field(key)? else {
        return Ok(());
    };
    let values: Vec<f64> = match node.value.as_array() {
        Some(items) => items.iter().filter_map(|v| v.as_f64()).collect(),
        None => node.value.as_f64().into_iter().collect(),
    };
    if values.iter().all(|v| *v == 0.0) && !values.is_empty() {
        return Ok(());
    }
    Err(node.error(format!(
        "the {model:?} model does not read `{key}` (it belongs to {}); set \"model\" to the lens \
         these values describe, or remove the key",
        readers
            .iter()
            .map(|r| format!("{r:?}"))
            .collect::<Vec<_>>()
            .join(" or ")
    )))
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
        d @ (Distortion::RadTan { .. } | Distortion::Equidistant { .. }) => {
            json!({"model": d.name(), "coefficients": d.coefficients()})
        }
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
