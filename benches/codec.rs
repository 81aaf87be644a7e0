//! Decoding and encoding one 4090 x 3072 RGB8 frame (System 1's size) in memory, as `correct` does per
//! frame: JPEG (libjpeg-turbo with the opt-in `turbojpeg` feature, the `image` crate's codecs
//! without it), PNG (the `png` crate at plumbline's settings) and binary PPM; and PPM read from and
//! written to a file, as the batch does (the file in the page cache; the write synced). Throughput
//! is in pixels.
//!
//! The frame codes like a photo: smooth shading, vertical bands and sensor noise, as the frames of
//! `benches/opencv_batch_baseline.py --make`, whose per-frame OpenCV times this bench is compared with
//! (README "Images").

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use plumbline::image::{
    decode_image, encode_image, read_image_with, write_image, Image, PixelFormat, ReadOptions,
};
use plumbline::synth::Rng;

/// System 1's frame size.
const WIDTH: u32 = 4090;
const HEIGHT: u32 = 3072;
/// Sensor noise of the test frame, in 8-bit levels.
const NOISE: f64 = 3.0;

/// A photo-like RGB8 frame (see the module docs).
fn frame() -> Image {
    let mut img = Image::new(WIDTH, HEIGHT, PixelFormat::Rgb8);
    let mut rng = Rng::new(14);
    let gains = [(150.0, 70.0), (120.0, 90.0), (90.0, 110.0)];
    for y in 0..HEIGHT as usize {
        for x in 0..WIDTH as usize {
            let (xf, yf) = (x as f64, y as f64);
            let shade = 0.5 + 0.25 * (xf / 410.0).sin() * (yf / 290.0).cos();
            let band = ((x / 173) * 97 + (y / 611) * 31) % 7;
            for (c, (a, b)) in gains.iter().enumerate() {
                let v = a * shade
                    + b * band as f64 / 7.0
                    + 20.0 * (xf / (60.0 + 15.0 * c as f64)).sin()
                    + NOISE * rng.normal();
                img.data[(y * WIDTH as usize + x) * 3 + c] = v.clamp(0.0, 255.0) as u8;
            }
        }
    }
    img
}

fn bench_codecs(c: &mut Criterion) {
    let img = frame();
    let mut group = c.benchmark_group("codec_4090x3072_rgb8");
    group.sample_size(10);
    group.throughput(Throughput::Elements(img.pixels() as u64));
    let options = ReadOptions::default();
    for ext in ["jpg", "png", "ppm"] {
        let name = format!("frame.{ext}");
        let path = Path::new(&name);
        let bytes = encode_image(&img, path).expect("encode");
        eprintln!("{name}: {} bytes", bytes.len());
        group.bench_function(format!("{ext}/encode"), |b| {
            b.iter(|| encode_image(&img, path).expect("encode"))
        });
        group.bench_function(format!("{ext}/decode"), |b| {
            b.iter(|| decode_image(&bytes, &name, &options).expect("decode"))
        });
    }
    let dir = std::env::temp_dir().join(format!("plumbline-codec-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("bench folder");
    let file = dir.join("frame.ppm");
    // Written once first, so `read_file` has its file when run alone (`-- read_file`).
    write_image(&img, &file).expect("write");
    group.bench_function("ppm/write_file", |b| {
        b.iter(|| write_image(&img, &file).expect("write"))
    });
    group.bench_function("ppm/read_file", |b| {
        b.iter(|| read_image_with(&file, &options).expect("read"))
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench_codecs);
criterion_main!(benches);
