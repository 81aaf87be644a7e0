//! Regenerates the demo's scene assets under `assets/scene/`: a 1024x768 camera with division
//! distortion, mounted with System 1's `R_ic` (eq. 26), twelve street views at the readings of
//! Table 3a for calibration and one held-out view, rendered anti-aliased with blur and noise and saved
//! as JPEG (quality 95), plus the camera file, the readings CSV and the truth.
//!
//! `cargo run --release --example make_assets`
use std::path::Path;

use image::codecs::jpeg::JpegEncoder;
use plumbline::geometry::Reading;
use plumbline::image::PixelFormat;
use plumbline::render::FacadeScene;
use plumbline::synth;

/// The held-out view's reading (degrees).
const HELD_OUT: (f64, f64) = (2.75, -4.4);

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene");
    std::fs::create_dir_all(dir.join("heldout"))?;
    let camera = synth::street_camera();
    let r_ic = synth::system1_r_ic();
    plumbline::io::write_camera(&dir.join("camera.json"), &camera)?;
    let mut csv = String::from("image,theta,phi\n");
    let mut views: Vec<(String, Reading, u64)> = synth::system1_readings()
        .into_iter()
        .enumerate()
        .map(|(i, r)| (format!("view{:02}.jpg", i + 1), r, 100 + i as u64))
        .collect();
    views.push((
        "heldout/heldout.jpg".into(),
        Reading::new(HELD_OUT.0, HELD_OUT.1)?,
        200,
    ));
    for (name, reading, seed) in &views {
        let scene = FacadeScene::street(*seed);
        let img = scene.render(&camera, &r_ic, reading, PixelFormat::Gray8, *seed)?;
        let file = std::fs::File::create(dir.join(name))?;
        let mut enc = JpegEncoder::new_with_quality(std::io::BufWriter::new(file), 95);
        enc.encode(
            &img.data,
            img.width,
            img.height,
            image::ExtendedColorType::L8,
        )?;
        let base = Path::new(name)
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        csv.push_str(&format!(
            "{base},{:.6},{:.6}\n",
            reading.theta_deg, reading.phi_deg
        ));
        println!("wrote {name}");
    }
    std::fs::write(dir.join("readings.csv"), csv)?;
    let truth = serde_json::json!({
        "R_ic": (0..3).map(|i| (0..3).map(|j| r_ic[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "scene_seeds": views.iter().map(|v| v.2).collect::<Vec<_>>(),
        "note": "R_ic is System 1's eq. (26) projected onto SO(3); views rendered by plumbline::render::FacadeScene::street(seed)",
    });
    std::fs::write(
        dir.join("truth.json"),
        serde_json::to_string_pretty(&truth)?,
    )?;
    Ok(())
}
