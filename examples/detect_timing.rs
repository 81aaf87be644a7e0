//! Detection stage times on a rendered 12 MP gray street view (System 1's 4090 x 3072 camera with
//! distortion), on the CPU twins and the GPU. `SAVE=path.png` also writes the frame (for
//! `benches/opencv_detect_baseline.py`). Medians of `RUNS` (default 5) detections.
use plumbline::detect::{predicted_vanishing_point, DetectOptions, Detector};
use plumbline::image::PixelFormat;
use plumbline::render::FacadeScene;
use plumbline::synth;
use plumbline::BackendChoice;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    plumbline::backend::quiet_device_select();
    let runs: usize = std::env::var("RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let cam = synth::system1_camera(true);
    let r_ic = synth::system1_r_ic();
    let reading = synth::system1_readings()[2];
    let mut scene = FacadeScene::street(7);
    scene.supersample = 2;
    let t = std::time::Instant::now();
    let img = scene.render(&cam, &r_ic, &reading, PixelFormat::Gray8, 1)?;
    eprintln!("rendered in {:.1} s", t.elapsed().as_secs_f64());
    if let Ok(p) = std::env::var("SAVE") {
        plumbline::image::write_image(&img, std::path::Path::new(&p))?;
    }
    let options = DetectOptions {
        min_length_px: 200.0,
        ..DetectOptions::default()
    };
    for backend in [BackendChoice::Cpu, BackendChoice::Gpu] {
        let mut det = match Detector::new(cam, options.clone(), backend) {
            Ok(d) => d,
            Err(e) => {
                eprintln!("{backend:?}: {e}");
                continue;
            }
        };
        for predicted in [false, true] {
            let vp = predicted
                .then(|| predicted_vanishing_point(&cam, &r_ic, &reading))
                .transpose()?;
            det.detect(&img, vp)?;
            let mut times = Vec::new();
            let mut lines = 0;
            for _ in 0..runs {
                let t = std::time::Instant::now();
                let d = det.detect(&img, vp)?;
                times.push((t.elapsed().as_secs_f64() * 1e3, d.times));
                lines = d.plumb_lines().len();
            }
            times.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (total, st) = times[times.len() / 2];
            println!(
                "{:<40} {:6} total {total:7.1} ms: gray {:6.1}, gradient+vote {:6.1}, segments {:6.1} ms; {lines} plumb lines",
                det.engine_name(),
                if predicted { "pencil" } else { "free" },
                st.gray_ms,
                st.vote_ms,
                st.segments_ms
            );
        }
    }
    Ok(())
}
