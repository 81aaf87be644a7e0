//! A small, fixed GPU workload for instruction counting (valgrind --tool=callgrind): three warps of a
//! 1024 x 768 RGB8 frame. Compare kernel variants by the instructions in lavapipe's JIT code.
use plumbline::geometry::{level, Camera, Distortion, Reading};
use plumbline::gpu::GpuContext;
use plumbline::image::{Image, PixelFormat};
use plumbline::warp::{gpu::GpuWarper, WarpMap};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cam = Camera::new(
        1024,
        768,
        1600.0,
        1600.0,
        515.0,
        381.0,
        Distortion::Division { lambda: -0.1 },
    )?;
    let r_ic = nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    let lv = level(&cam, &r_ic, &Reading::new(-5.6, -6.6)?, None, None)?;
    let map = WarpMap::correction(&cam, &lv.h12, (1024, 768))?;
    let format = match std::env::var("FORMAT").as_deref() {
        Ok("rgba8") => PixelFormat::Rgba8,
        Ok("gray8") => PixelFormat::Gray8,
        _ => PixelFormat::Rgb8,
    };
    let mut src = Image::new(1024, 768, format);
    for (i, v) in src.data.iter_mut().enumerate() {
        *v = (i * 7 % 251) as u8;
    }
    let ctx = GpuContext::new_headless()?;
    let mut g = GpuWarper::new(&ctx.device, &ctx.queue)?;
    let mut out = Image::new(0, 0, format);
    let n: usize = std::env::var("WARPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    for _ in 0..n {
        g.warp_into(&map, &src, &mut out)?;
    }
    println!(
        "checksum {}",
        out.data.iter().map(|&b| b as u64).sum::<u64>()
    );
    Ok(())
}
