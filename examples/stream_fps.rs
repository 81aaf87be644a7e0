//! Frames per second of a 12 MP RGB8 stream levelled end to end through `Corrector::correct_stream`
//! (upload of frame n+1 overlapping the work on frame n on the GPU; readback included), on each backend
//! that opens, beside one frame at a time (`correct_into`). System 1's camera with distortion and
//! Table 3a's third reading; the stream pulls the frames one at a time (borrowed here, so no copy is
//! timed). Run `stream_fps [FRAMES]` (default 30); `benches/device_check.sh` runs it on a real GPU.
use std::time::Instant;

use plumbline::correct::{Corrector, CorrectorOptions};
use plumbline::image::{Image, PixelFormat};
use plumbline::{synth, BackendChoice};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    plumbline::backend::quiet_device_select();
    let frames: usize = std::env::args()
        .nth(1)
        .map(|n| n.parse())
        .transpose()?
        .unwrap_or(30);
    let cam = synth::system1_camera(true);
    let reading = synth::system1_readings()[2];
    let mut src = Image::new(cam.width, cam.height, PixelFormat::Rgb8);
    for (i, v) in src.data.iter_mut().enumerate() {
        *v = (i * 7 % 251) as u8;
    }
    for backend in [BackendChoice::Gpu, BackendChoice::Cpu] {
        let options = CorrectorOptions {
            backend,
            ..CorrectorOptions::default()
        };
        let mut corrector = match Corrector::new(cam, synth::system1_r_ic(), options) {
            Ok(c) => c,
            Err(e) => {
                println!("{backend:?}: not available ({e})");
                continue;
            }
        };
        let mut out = Image::new(0, 0, src.format);
        corrector.correct_into(&src, &reading, &mut out)?;
        let t = Instant::now();
        for _ in 0..frames {
            corrector.correct_into(&src, &reading, &mut out)?;
        }
        let single = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut done = 0usize;
        corrector.correct_stream((0..frames).map(|_| (&src, reading)), |_, _, _, _| {
            done += 1;
            Ok(())
        })?;
        let stream = t.elapsed().as_secs_f64();
        println!(
            "{}: one at a time {:.1} ms/frame ({:.1} fps); stream of {done} {:.1} ms/frame ({:.1} fps)",
            corrector.engine_name(),
            single * 1e3 / frames as f64,
            frames as f64 / single,
            stream * 1e3 / done as f64,
            done as f64 / stream
        );
    }
    Ok(())
}
