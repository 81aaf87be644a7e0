//! Quick timing of the CPU and GPU warps on a 4090 x 3072 frame (System 1 camera, distorted): best of
//! several runs, per stage on the GPU. Flags: `--cpu-only`, `--gpu-only`, `--rgba`, `--gray`, `--rgb16`, `--staged`
//! (force the staging-buffer path discrete GPUs use). `cargo bench --bench warp` gives the statistics.
use plumbline::geometry::level;
use plumbline::gpu::GpuContext;
use plumbline::image::{Image, PixelFormat};
use plumbline::synth;
use plumbline::warp::{gpu::GpuWarper, warp_cpu_into, WarpMap};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cam = synth::system1_camera(true);
    let reading = synth::system1_readings()[2];
    let lv = level(&cam, &synth::system1_r_ic(), &reading, None, None)?;
    let map = WarpMap::correction(&cam, &lv.h12, (cam.width, cam.height))?;
    let fmt = if std::env::args().any(|a| a == "--rgba") {
        PixelFormat::Rgba8
    } else if std::env::args().any(|a| a == "--gray") {
        PixelFormat::Gray8
    } else if std::env::args().any(|a| a == "--rgb16") {
        PixelFormat::Rgb16
    } else {
        PixelFormat::Rgb8
    };
    let mut src = Image::new(cam.width, cam.height, fmt);
    for (i, v) in src.data.iter_mut().enumerate() {
        *v = (i * 7 % 251) as u8;
    }
    let mut dst = Image::new(0, 0, fmt);
    let mut cpu_best = f64::MAX;
    let cpu_runs = if std::env::args().any(|a| a == "--gpu-only") {
        0
    } else {
        4
    };
    for _ in 0..cpu_runs {
        let t = Instant::now();
        warp_cpu_into(&map, &src, &mut dst)?;
        cpu_best = cpu_best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    if cpu_runs > 0 {
        println!("cpu best {cpu_best:.1} ms");
    }
    if std::env::args().any(|a| a == "--cpu-only") {
        return Ok(());
    }
    let ctx = GpuContext::open(!std::env::args().any(|a| a == "--staged"))?;
    let mut g = GpuWarper::new(&ctx.device, &ctx.queue)?;
    let tiles = g.plan(&map, src.format)?;
    let mut best = f64::MAX;
    for _ in 0..20 {
        let t = Instant::now();
        g.upload(0, &map, &src, &tiles[0])?;
        let t1 = t.elapsed();
        g.dispatch(0, src.format, &map, &tiles[0])?;
        ctx.device.poll(wgpu::PollType::wait_indefinitely())?;
        let t2 = t.elapsed();
        g.readback(0, &mut dst)?;
        let t3 = t.elapsed();
        best = best.min((t2 - t1).as_secs_f64() * 1e3);
        println!(
            "gpu upload {:.1} kernel {:.1} readback {:.1} total {:.1} ms",
            t1.as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3,
            (t3 - t2).as_secs_f64() * 1e3,
            t3.as_secs_f64() * 1e3
        );
    }
    println!("best kernel {best:.1} ms");
    Ok(())
}
