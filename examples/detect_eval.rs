//! Renders facade views with known truth, detects plumb lines on one backend (`BACKEND=cpu|gpu|auto`,
//! default cpu) with and without the predicted vanishing point, and prints recall, precision and
//! endpoint error per view. `VIEWS=n` (default 4); `FALSE=1` also lists the false detections.
use plumbline::detect::score::score_detection;
use plumbline::detect::{predicted_vanishing_point, DetectOptions, Detector};
use plumbline::geometry::{Camera, Distortion};
use plumbline::image::PixelFormat;
use plumbline::render::FacadeScene;
use plumbline::synth;
use plumbline::BackendChoice;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    plumbline::backend::quiet_device_select();
    let views: usize = std::env::var("VIEWS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(4);
    let backend: BackendChoice = std::env::var("BACKEND").unwrap_or("cpu".into()).parse()?;
    let camera = Camera::new(
        1024,
        768,
        1100.0,
        1100.0,
        515.0,
        380.0,
        Distortion::Division { lambda: -0.12 },
    )?;
    let r_ic = synth::system1_nominal_mount();
    let readings = synth::system1_readings();
    let mut det = Detector::new(camera, DetectOptions::default(), backend)?;
    for v in 0..views {
        let scene = FacadeScene::street(100 + v as u64);
        let reading = readings[v % readings.len()];
        let t = std::time::Instant::now();
        let img = scene.render(&camera, &r_ic, &reading, PixelFormat::Gray8, v as u64)?;
        let render_ms = t.elapsed().as_secs_f64() * 1e3;
        let truth = scene.plumb_lines(&camera, &r_ic, &reading, 5.0)?;
        let d_min = det.options().min_length_px;
        if std::env::var("SAVE").is_ok() {
            plumbline::image::write_image(
                &img,
                std::path::Path::new(&format!("/tmp/view{v}.png")),
            )?;
        }
        for mode in ["free", "pencil"] {
            let vp = (mode == "pencil")
                .then(|| predicted_vanishing_point(&camera, &r_ic, &reading))
                .transpose()?;
            let d = det.detect(&img, vp)?;
            let s = score_detection(&camera, &d.plumb_lines(), &truth, d_min);
            if std::env::var("MISSED").is_ok() {
                for tl in &truth {
                    let one = score_detection(&camera, &d.plumb_lines(), &[*tl], d_min);
                    if one.counts[0] == 1 && one.counts[1] == 0 {
                        println!(
                            "  missed {:?} len {:.0}",
                            tl.map(|v| v.round()),
                            ((tl[2] - tl[0]).powi(2) + (tl[3] - tl[1]).powi(2)).sqrt()
                        );
                    }
                }
            }
            if std::env::var("FALSE").is_ok() {
                for l in d.plumb_lines() {
                    if score_detection(&camera, &[l], &truth, d_min).counts[3] == 0 {
                        println!("  false {:?}", l.map(|v| v.round()));
                    }
                }
            }
            println!(
                "view {v} {mode:6} render {render_ms:.0} ms | truth {} found {} det {} ok {} (all {}) | recall {:.3} precision {:.3} endpoint {:.3} px | {:.1}/{:.1}/{:.1} ms",
                s.counts[0], s.counts[1], s.counts[2], s.counts[3], d.lines.len(), s.recall, s.precision, s.median_endpoint_px,
                d.times.gray_ms, d.times.vote_ms, d.times.segments_ms
            );
        }
    }
    Ok(())
}
