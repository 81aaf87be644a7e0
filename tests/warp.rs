//! The fused warp against an independent float64 bilinear reference, on the CPU twin and on the GPU
//! (lavapipe in CI), for every pixel type; tiling and streaming; shader validation with naga.
//!
//! Tolerances (inside the valid region): mean absolute difference <= 0.3 levels and 99.9th percentile
//! <= 1 level of the type's range; outside, exactly 0. Pixels whose reference source lies within
//! `BOUNDARY_EXCLUSION_PX` of the valid region's edge are left out (f32 and f64 may disagree there).

use crate::util::gpu;

use nalgebra::{Matrix3, Vector2, Vector3};
use plumbline::geometry::{level, Camera, Distortion, Reading};
use plumbline::image::{Image, PixelFormat};
use plumbline::synth::Rng;
use plumbline::warp::gpu::GpuWarper;
use plumbline::warp::{warp_cpu, WarpMap};

const MEAN_TOLERANCE: f64 = 0.3;
const P999_TOLERANCE: f64 = 1.0;
const BOUNDARY_EXCLUSION_PX: f64 = 1e-3;

const ALL_FORMATS: [PixelFormat; 8] = PixelFormat::ALL;

/// A test frame with sharp edges (checker), smooth shading and noise in every channel.
fn test_image(width: u32, height: u32, format: PixelFormat, seed: u64) -> Image {
    let mut rng = Rng::new(seed);
    let mut img = Image::new(width, height, format);
    let c = format.channels() as usize;
    let b = format.bytes_per_channel() as usize;
    let max = format.max_value() as f64;
    for y in 0..height as usize {
        for x in 0..width as usize {
            for ch in 0..c {
                let checker = if ((x / 13) + (y / 11) + ch) % 2 == 0 {
                    0.75
                } else {
                    0.2
                };
                let shade = 0.15 * ((x as f64 / 37.0 + ch as f64).sin() * (y as f64 / 23.0).cos());
                let v = ((checker + shade) * max + rng.normal() * 0.01 * max)
                    .clamp(0.0, max)
                    .round();
                let off = ((y * width as usize + x) * c + ch) * b;
                if b == 1 {
                    img.data[off] = v as u8;
                } else {
                    img.data[off..off + 2].copy_from_slice(&(v as u16).to_le_bytes());
                }
            }
        }
    }
    img
}

fn test_camera(width: u32, height: u32) -> Camera {
    Camera::new(
        width,
        height,
        0.9 * width as f64,
        0.9 * width as f64,
        width as f64 * 0.52,
        height as f64 * 0.47,
        Distortion::Division { lambda: -0.25 },
    )
    .expect("camera")
}

/// The levelling homography of a tilted view of the test camera.
fn correction_h(width: u32, height: u32) -> Matrix3<f64> {
    let cam = test_camera(width, height);
    let r_ic = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    level(
        &cam,
        &r_ic,
        &Reading::new(6.0, -4.0).expect("reading"),
        None,
        None,
    )
    .expect("level")
    .h12
}

/// A correction map for a tilted view of the test camera.
fn correction_map(width: u32, height: u32) -> WarpMap {
    WarpMap::correction(
        &test_camera(width, height),
        &correction_h(width, height),
        (width, height),
    )
    .expect("map")
}

/// The reference mapping, built independently of `WarpMap`: `H^-1` by nalgebra, then the camera's
/// closed-form distortion (`Camera::distort_pixel`), in f64.
fn reference_source(map: &WarpMap, x: f64, y: f64) -> Option<Vector2<f64>> {
    let h = map.inverse.try_inverse()?; // recover H, then invert it again independently
    let q = h.try_inverse()? * Vector3::new(x, y, 1.0);
    if q.z <= 0.0 {
        return None;
    }
    let u = Vector2::new(q.x / q.z, q.y / q.z);
    let s = match map.lens {
        None => u,
        Some(m) => Camera::new(
            map.src_size.0,
            map.src_size.1,
            m.fx,
            m.fy,
            m.cx,
            m.cy,
            m.distortion,
        )
        .ok()?
        .distort_pixel(&u)?,
    };
    // Inside the pixel centres, or within the slack of them and sampled on the border.
    let (w, hh) = (map.src_size.0 as f64 - 1.0, map.src_size.1 as f64 - 1.0);
    let e = plumbline::warp::SOURCE_SLACK_PX;
    let inside = s.x >= -e && s.y >= -e && s.x <= w + e && s.y <= hh + e;
    inside.then(|| Vector2::new(s.x.clamp(0.0, w), s.y.clamp(0.0, hh)))
}

/// Independent float64 reference: the reference mapping and bilinear in f64, rounded.
fn reference_sample(map: &WarpMap, src: &Image, x: u32, y: u32, c: u32) -> Option<f64> {
    let s = reference_source(map, x as f64, y as f64)?;
    let (w, h) = (src.width, src.height);
    let x0 = s.x.floor() as u32;
    let y0 = s.y.floor() as u32;
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let (fx, fy) = (s.x - x0 as f64, s.y - y0 as f64);
    let v = |xx, yy| src.sample(xx, yy, c) as f64;
    let top = v(x0, y0) * (1.0 - fx) + v(x1, y0) * fx;
    let bottom = v(x0, y1) * (1.0 - fx) + v(x1, y1) * fx;
    Some((top * (1.0 - fy) + bottom * fy).round())
}

/// Whether the reference source of (x, y) is within `BOUNDARY_EXCLUSION_PX` of the region's edge.
fn near_boundary(map: &WarpMap, x: u32, y: u32) -> bool {
    let e = BOUNDARY_EXCLUSION_PX;
    let (x, y) = (x as f64, y as f64);
    let inside = [(0.0, 0.0), (e, 0.0), (-e, 0.0), (0.0, e), (0.0, -e)]
        .iter()
        .map(|(dx, dy)| reference_source(map, x + dx, y + dy).is_some())
        .collect::<Vec<_>>();
    inside.iter().any(|&i| i) && !inside.iter().all(|&i| i)
}

struct Comparison {
    mean: f64,
    p999: f64,
    nonzero_outside: usize,
    valid: usize,
}

fn compare(map: &WarpMap, src: &Image, out: &Image) -> Comparison {
    assert_eq!(
        (out.width, out.height, out.format),
        (map.out_size.0, map.out_size.1, src.format)
    );
    let scale = if src.format.bytes_per_channel() == 1 {
        1.0
    } else {
        1.0 / 257.0
    };
    let mut diffs = Vec::new();
    let mut nonzero_outside = 0;
    for y in 0..out.height {
        for x in 0..out.width {
            if near_boundary(map, x, y) {
                continue;
            }
            for c in 0..src.format.channels() {
                let got = out.sample(x, y, c) as f64;
                match reference_sample(map, src, x, y, c) {
                    Some(r) => diffs.push((got - r).abs() * scale),
                    None => nonzero_outside += (got != 0.0) as usize,
                }
            }
        }
    }
    let valid = diffs.len();
    diffs.sort_by(f64::total_cmp);
    let mean = diffs.iter().sum::<f64>() / valid.max(1) as f64;
    let p999 = diffs
        .get((valid as f64 * 0.999) as usize)
        .copied()
        .unwrap_or(0.0);
    Comparison {
        mean,
        p999,
        nonzero_outside,
        valid,
    }
}

fn assert_close(what: &str, c: &Comparison) {
    eprintln!(
        "{what}: mean {:.4}, p99.9 {:.3} levels over {} samples; {} non-zero outside",
        c.mean, c.p999, c.valid, c.nonzero_outside
    );
    assert!(c.valid > 1000, "{what}: too few valid samples");
    assert!(c.mean <= MEAN_TOLERANCE, "{what}: mean {}", c.mean);
    assert!(c.p999 <= P999_TOLERANCE, "{what}: p99.9 {}", c.p999);
    assert_eq!(
        c.nonzero_outside, 0,
        "{what}: non-zero samples outside the valid region"
    );
}

#[test]
fn every_shader_validates_with_naga() {
    use plumbline::detect::gpu as detect;
    use plumbline::detect::gradient;
    use plumbline::detect::hough::HoughParams;
    use plumbline::warp::gpu as warp;

    /// The value of the module-scope `const NAME: u32`.
    fn const_u32(module: &naga::Module, name: &str) -> Option<u32> {
        let (_, c) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))?;
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => Some(v),
            _ => None,
        }
    }

    // The sources exactly as the library compiles them, each entry point's workgroup size, and the
    // shader constants the Rust side sizes its buffers and dispatches with.
    let wg = |x: u32| [x, 1, 1];
    let shaders = [
        (
            "warp",
            warp::WARP_WGSL,
            vec![("main", wg(warp::WORKGROUP_SIZE))],
            vec![
                ("GROUP_PIXELS", warp::GROUP_PIXELS),
                (
                    "TEXTURE_ROW_SHIFT",
                    warp::TEXTURE_ROW_WORDS.trailing_zeros() as u64,
                ),
            ],
        ),
        (
            "gradient",
            detect::GRADIENT_WGSL,
            vec![
                ("main", wg(detect::WORKGROUP_SIZE)),
                ("dispatch_args", wg(detect::DISPATCH_ARGS_WORKGROUP_SIZE)),
            ],
            vec![
                ("GRAY_PAD", detect::GRAY_PAD as u64),
                ("STRIP_ROWS", detect::GRADIENT_STRIP_ROWS as u64),
                (
                    "ORIENTATION_HALF_ROWS",
                    gradient::ORIENTATION_HALF_ROWS as u64,
                ),
                ("ORIENTATION_BITS", gradient::ORIENTATION_BITS as u64),
                ("SUBPIXEL_STEPS", gradient::SUBPIXEL_STEPS as u64),
                ("MAX_GROUPS_X", detect::MAX_GROUPS_X as u64),
                (
                    "MODE_RHO_THETA",
                    plumbline::detect::hough::MODE_RHO_THETA as u64,
                ),
            ],
        ),
        (
            "hough",
            detect::HOUGH_WGSL,
            vec![("main", wg(detect::WORKGROUP_SIZE))],
            vec![
                (
                    "MODE_RHO_THETA",
                    plumbline::detect::hough::MODE_RHO_THETA as u64,
                ),
                ("ORIENTATION_BITS", gradient::ORIENTATION_BITS as u64),
                ("SUBPIXEL_STEPS", gradient::SUBPIXEL_STEPS as u64),
            ],
        ),
    ];
    assert!(warp::TEXTURE_ROW_WORDS.is_power_of_two());
    // The warp's border slack is the CPU twin's.
    let module = naga::front::wgsl::parse_str(warp::WARP_WGSL).expect("warp parses");
    let slack = module
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some("SOURCE_SLACK"))
        .map(|(_, c)| &module.global_expressions[c.init]);
    assert!(
        matches!(slack, Some(naga::Expression::Literal(naga::Literal::F32(v)))
            if f64::from(*v) == plumbline::warp::SOURCE_SLACK_PX),
        "warp.wgsl's SOURCE_SLACK is {slack:?}, not warp::SOURCE_SLACK_PX"
    );
    // Every file under shaders/ is (part of) a source the library compiles.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    for entry in std::fs::read_dir(&dir).expect("shaders/") {
        let path = entry.expect("entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        let text = std::fs::read_to_string(&path).expect("read shader");
        assert!(
            shaders.iter().any(|(_, source, ..)| source.contains(&text)),
            "{} is not part of any shader the library compiles",
            path.display()
        );
    }
    // The detection kernels' parameter block is `HoughParams`, field for field.
    macro_rules! offsets {
        ($($field:ident),* $(,)?) => {
            [$((stringify!($field), std::mem::offset_of!(HoughParams, $field) as u32)),*]
        };
    }
    let hough_fields = offsets!(
        width,
        height,
        first_row,
        band_rows,
        edge_capacity,
        threshold2,
        tan_band,
        mode,
        gate,
        sin_gate,
        thetas,
        theta_min,
        theta_step,
        rhos,
        rho_min,
        rho_step,
        cx,
        cy,
        bins,
        x_min,
        bin_px,
        y_ref,
        vp_x,
        vp_y,
        vp_w,
        gray_first_row,
        mapped,
        map_nx,
        map_ny,
        map_inv_step_x,
        map_inv_step_y,
    );
    for (name, text, entry_points, constants) in &shaders {
        let module = naga::front::wgsl::parse_str(text)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(text)));
        let info = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {e:?}"));
        assert_eq!(
            module.entry_points.len(),
            entry_points.len(),
            "{name}: entry points {:?}",
            module
                .entry_points
                .iter()
                .map(|ep| &ep.name)
                .collect::<Vec<_>>()
        );
        for ep in &module.entry_points {
            let want = entry_points
                .iter()
                .find(|(n, _)| *n == ep.name)
                .unwrap_or_else(|| panic!("{name}: unexpected entry point {}", ep.name));
            assert_eq!(
                ep.workgroup_size, want.1,
                "{name}: workgroup size of {}",
                ep.name
            );
        }
        for (constant, value) in constants {
            assert_eq!(
                const_u32(&module, constant).map(u64::from),
                Some(*value),
                "{name}: const {constant}"
            );
        }
        if *name != "warp" {
            let (span, members) = module
                .types
                .iter()
                .find_map(|(_, t)| match &t.inner {
                    naga::TypeInner::Struct { members, span }
                        if t.name.as_deref() == Some("Params") =>
                    {
                        Some((*span, members))
                    }
                    _ => None,
                })
                .unwrap_or_else(|| panic!("{name}: no struct Params"));
            assert_eq!(
                span as usize,
                size_of::<HoughParams>(),
                "{name}: Params size"
            );
            let named: Vec<(&str, u32)> = members
                .iter()
                .filter_map(|m| m.name.as_deref().map(|n| (n, m.offset)))
                .filter(|(n, _)| !n.starts_with("pad"))
                .collect();
            assert_eq!(named, hough_fields, "{name}: Params fields and offsets");
        }
        // Specialise the pipeline constants the way the warp pipelines do, for every pixel type
        // (constant folding can fail only here, e.g. an over-wide shift).
        if module
            .overrides
            .iter()
            .any(|(_, o)| o.name.as_deref() == Some("CHANNELS"))
        {
            for (format, image_layout) in ALL_FORMATS.iter().flat_map(|f| [(*f, true), (*f, false)])
            {
                let mut constants = naga::back::PipelineConstants::default();
                constants.insert(
                    "IMAGE_LAYOUT".to_string(),
                    if image_layout { 1.0 } else { 0.0 },
                );
                constants.insert("CHANNELS".to_string(), format.channels() as f64);
                constants.insert("BYTES".to_string(), format.bytes_per_channel() as f64);
                constants.insert(
                    "SRC_BPP".to_string(),
                    warp::texture_bytes_per_pixel(format) as f64,
                );
                naga::back::pipeline_constants::process_overrides(
                    &module,
                    &info,
                    Some((naga::ShaderStage::Compute, "main")),
                    &constants,
                )
                .unwrap_or_else(|e| panic!("{name} for {}: {e:?}", format.name()));
            }
        }
    }
}

#[test]
fn cpu_warp_matches_the_f64_reference_on_every_pixel_type() {
    let (w, h) = (317, 241);
    let map = correction_map(w, h);
    for (i, format) in ALL_FORMATS.iter().enumerate() {
        let src = test_image(w, h, *format, i as u64);
        let out = warp_cpu(&map, &src).expect("cpu warp");
        assert_close(
            &format!("cpu {}", format.name()),
            &compare(&map, &src, &out),
        );
    }
}

/// The largest difference of a CPU 16-bit sample from the rounded float64 reference, sixteen-bit
/// levels: the twin maps 16-bit frames in f64 and blends in f32 (within 0.02 levels of exact), so
/// it differs only where the exact value lies near a half level. In f32 positions with 11-bit
/// weights it was 25 levels off on this frame.
const CPU16_MAX_LEVELS: f64 = 1.0;
/// The share of CPU 16-bit samples that may differ from the rounded reference at all.
const CPU16_DIFFERING_SHARE: f64 = 0.03;

/// 16-bit white noise of full contrast (every neighbour up to 65535 levels apart, so a position
/// 2^-12 px off moves a sample 16 levels) through a distorted correction, 2400 px wide so that
/// positions reach 2000 px from the origin: the CPU twin gives the float64 reference's samples, to
/// its rounding, on gray and RGBA.
#[test]
fn the_cpu_16_bit_warp_is_exact_to_rounding_on_full_contrast_noise() {
    let (w, h) = (2400, 240);
    let map = correction_map(w, h);
    for format in [PixelFormat::Gray16, PixelFormat::Rgba16] {
        let mut rng = Rng::new(16);
        let mut src = Image::new(w, h, format);
        for pair in src.data.chunks_exact_mut(2) {
            pair.copy_from_slice(&((rng.uniform() * 65535.0).round() as u16).to_le_bytes());
        }
        let out = warp_cpu(&map, &src).expect("cpu warp");
        let (mut worst, mut differing, mut valid) = (0.0f64, 0usize, 0usize);
        for y in 0..h {
            for x in 0..w {
                if near_boundary(&map, x, y) {
                    continue;
                }
                for c in 0..format.channels() {
                    if let Some(r) = reference_sample(&map, &src, x, y, c) {
                        let d = (out.sample(x, y, c) as f64 - r).abs();
                        worst = worst.max(d);
                        differing += usize::from(d > 0.0);
                        valid += 1;
                    }
                }
            }
        }
        let share = differing as f64 / valid.max(1) as f64;
        eprintln!(
            "{}: {valid} samples, worst {worst}, differing {share:.4}",
            format.name()
        );
        assert!(valid > 50_000, "{}: too few samples", format.name());
        assert!(
            worst <= CPU16_MAX_LEVELS,
            "{}: worst {worst}",
            format.name()
        );
        assert!(
            share <= CPU16_DIFFERING_SHARE,
            "{}: {share} differ",
            format.name()
        );
    }
}

#[test]
fn gpu_warp_matches_the_f64_reference_on_every_pixel_type() {
    let Some(ctx) = gpu() else { return };
    let warper = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
    if ctx.info.device_type == wgpu::DeviceType::Cpu {
        assert!(
            warper.maps_directly(),
            "lavapipe should map storage buffers directly"
        );
    }
    let (w, h) = (317, 241);
    let map = correction_map(w, h);
    assert!(warper.uses_image_layout(w));
    // Both input layouts: one texel per pixel with textureGather, and the words layout that frames
    // wider than the adapter's largest texture use.
    for linear in [false, true] {
        let options = plumbline::warp::gpu::GpuWarperOptions {
            input_layout: if linear {
                plumbline::warp::gpu::InputLayout::Words
            } else {
                plumbline::warp::gpu::InputLayout::Auto
            },
            ..Default::default()
        };
        let mut warper = GpuWarper::with_options(&ctx.device, &ctx.queue, options).expect("warper");
        for (i, format) in ALL_FORMATS.iter().enumerate() {
            let src = test_image(w, h, *format, i as u64);
            let out = warper.warp(&map, &src).expect("gpu warp");
            assert_close(
                &format!("gpu {} linear={linear} ({})", format.name(), ctx.describe()),
                &compare(&map, &src, &out),
            );
        }
    }
}

#[test]
fn the_staged_upload_path_of_discrete_gpus_matches_too() {
    if gpu().is_none() {
        return;
    }
    let ctx = plumbline::gpu::GpuContext::open(false).expect("device without direct mapping");
    assert!(!ctx
        .device
        .features()
        .contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS));
    let mut warper = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
    let (w, h) = (317, 241);
    let map = correction_map(w, h);
    for (i, format) in [PixelFormat::Rgb8, PixelFormat::Gray16].iter().enumerate() {
        let src = test_image(w, h, *format, 70 + i as u64);
        let out = warper.warp(&map, &src).expect("gpu warp");
        assert_close(
            &format!("gpu staged {}", format.name()),
            &compare(&map, &src, &out),
        );
    }
}

#[test]
fn plain_homography_warp_matches_on_both_backends() {
    let (w, h) = (200, 150);
    let hm = Matrix3::new(0.9, 0.12, 15.0, -0.1, 1.05, 8.0, 1e-4, -2e-4, 1.0);
    let map = WarpMap::homography(&hm, (w, h), (230, 170)).expect("map");
    let src = test_image(w, h, PixelFormat::Rgb8, 99);
    assert_close(
        "cpu homography",
        &compare(&map, &src, &warp_cpu(&map, &src).expect("cpu")),
    );
    if let Some(ctx) = gpu() {
        let mut warper = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
        assert_close(
            "gpu homography",
            &compare(&map, &src, &warper.warp(&map, &src).expect("gpu")),
        );
    }
}

#[test]
fn tiled_frames_equal_untiled_frames() {
    let Some(ctx) = gpu() else { return };
    let (w, h) = (301, 257);
    let map = correction_map(w, h);
    let src = test_image(w, h, PixelFormat::Rgba16, 5);
    let mut whole = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
    let expected = whole.warp(&map, &src).expect("untiled");
    // Force bindings of 80 rows (a stand-in for a 50 MP frame against a 128 MiB binding); the tilt makes
    // one output row read ~40 input rows, so bands come out at a few dozen rows.
    let options = plumbline::warp::gpu::GpuWarperOptions {
        max_binding_bytes: Some(80 * w as u64 * 8),
        ..Default::default()
    };
    let mut tiled = GpuWarper::with_options(&ctx.device, &ctx.queue, options).expect("warper");
    let tiles = tiled.plan(&map, src.format).expect("plan");
    assert!(
        tiles.len() >= 4,
        "expected tiling, got {} tiles",
        tiles.len()
    );
    let got = tiled.warp(&map, &src).expect("tiled");
    assert_eq!(got, expected, "tiling changed the result");
}

/// Each frame warped by its map through [`GpuWarper::warp_stream`], with its index, as handed out.
fn stream_all(warper: &mut GpuWarper, maps: &[WarpMap], frames: &[Image]) -> Vec<(usize, Image)> {
    let mut streamed = Vec::new();
    warper
        .warp_stream(maps.iter().copied().zip(frames.iter()), |i, _, img| {
            streamed.push((i, img.clone()));
            Ok(())
        })
        .expect("stream");
    streamed
}

/// A frame turned a quarter turn about its centre: each output row reads every input row.
fn quarter_turn(w: u32, h: u32) -> WarpMap {
    let cy = (h - 1) as f64 / 2.0;
    // Input centre (cx, cy) onto the output's (cy, cx): x' = 2 cy - y, y' = x.
    let hm = Matrix3::new(0.0, -1.0, 2.0 * cy, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    WarpMap::homography(&hm, (w, h), (h, w)).expect("map")
}

#[test]
fn a_frame_over_the_device_limits_fails_on_gpu_and_goes_to_the_cpu_on_auto() {
    let Some(ctx) = gpu() else { return };
    let (w, h) = (64, 96);
    let turned = quarter_turn(w, h);
    let straight = correction_map(w, h);
    let frames: Vec<Image> = (0..3)
        .map(|i| test_image(w, h, PixelFormat::Rgba16, 60 + i))
        .collect();
    // A 16 KiB binding holds 32 input rows of 512 bytes: enough for the slight tilt of the
    // correction map in bands, never for the quarter turn, whose every output row reads all 96.
    let strict = plumbline::warp::gpu::GpuWarperOptions {
        max_binding_bytes: Some(16384),
        ..Default::default()
    };
    let mut refusing = GpuWarper::with_options(&ctx.device, &ctx.queue, strict).expect("warper");
    let err = refusing
        .warp(&turned, &frames[0])
        .expect_err("over the limits");
    assert!(
        matches!(err, plumbline::Error::DeviceLimit(_))
            && err.to_string().contains("--backend cpu"),
        "{err}"
    );
    assert_eq!(refusing.cpu_frames(), 0);
    // The same judgement ahead of the warp (a batch fails that frame alone, named): the refusing
    // warper's fit refuses it and passes the straight map; a falling-back or CPU warper's holds all.
    let fit = refusing.device_fit();
    assert!(matches!(
        fit.check(&turned, PixelFormat::Rgba16),
        Err(plumbline::Error::DeviceLimit(_))
    ));
    fit.check(&straight, PixelFormat::Rgba16)
        .expect("bands fit");
    plumbline::warp::Warper::Cpu
        .device_fit()
        .check(&turned, PixelFormat::Rgba16)
        .expect("the CPU holds any frame");
    // Auto's warper levels it on the CPU: the CPU twin's result, byte for byte, one or many.
    let falling = plumbline::warp::gpu::GpuWarperOptions {
        cpu_fallback: true,
        ..strict
    };
    let mut warper = GpuWarper::with_options(&ctx.device, &ctx.queue, falling).expect("warper");
    warper
        .device_fit()
        .check(&turned, PixelFormat::Rgba16)
        .expect("the CPU twin takes it");
    let single = warper.warp(&turned, &frames[0]).expect("fallback");
    assert_eq!(single, warp_cpu(&turned, &frames[0]).expect("cpu"));
    assert_eq!(warper.cpu_frames(), 1);
    let streamed = stream_all(&mut warper, &[straight, turned, straight], &frames);
    let order: Vec<usize> = streamed.iter().map(|(i, _)| *i).collect();
    assert_eq!(order, [0, 1, 2], "frames handed out in order");
    assert_eq!(streamed[1].1, warp_cpu(&turned, &frames[1]).expect("cpu"));
    let mut alone = GpuWarper::with_options(&ctx.device, &ctx.queue, strict).expect("warper");
    for i in [0, 2] {
        let expected = alone
            .warp(&straight, &frames[i])
            .expect("within the limits");
        assert_eq!(streamed[i].1, expected, "frame {i} stays on the GPU");
    }
    assert_eq!(warper.cpu_frames(), 2);
}

#[test]
fn streamed_frames_equal_single_frames_and_gpu_agrees_with_cpu() {
    let Some(ctx) = gpu() else { return };
    let mut warper = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
    let (w, h) = (160, 120);
    let frames: Vec<Image> = (0..5)
        .map(|i| test_image(w, h, PixelFormat::Rgb8, 40 + i))
        .collect();
    let maps: Vec<WarpMap> = (0..5).map(|_| correction_map(w, h)).collect();
    let streamed = stream_all(&mut warper, &maps, &frames);
    assert_eq!(streamed.len(), 5);
    for (i, img) in &streamed {
        let single = warper.warp(&maps[*i], &frames[*i]).expect("single");
        assert_eq!(img, &single, "frame {i}");
        let cpu = warp_cpu(&maps[*i], &frames[*i]).expect("cpu");
        let differ = img
            .data
            .iter()
            .zip(&cpu.data)
            .filter(|(a, b)| a != b)
            .count();
        // GPU (f32 mapping) and CPU (f64 mapping) agree to one level except at rare rounding ties.
        let max = img
            .data
            .iter()
            .zip(&cpu.data)
            .map(|(a, b)| (*a as i32 - *b as i32).abs())
            .max();
        assert!(
            max <= Some(1) || differ * 1000 < img.data.len(),
            "frame {i}: {differ} differ"
        );
    }
}

#[test]
fn a_50_megapixel_rgba16_frame_is_tiled_not_refused() {
    let Some(ctx) = gpu() else { return };
    let (w, h) = (8192u32, 6144u32); // 50.3 MP x 8 B = 403 MB, beyond a 128 MiB storage binding
    let mut src = Image::new(w, h, PixelFormat::Rgba16);
    for (i, v) in src.data.chunks_exact_mut(2).enumerate() {
        v.copy_from_slice(&(((i * 2654435761) >> 7) as u16).to_le_bytes());
    }
    let cam = Camera::new(
        w,
        h,
        7000.0,
        7000.0,
        4100.0,
        3060.0,
        Distortion::Division { lambda: -0.1 },
    )
    .expect("camera");
    let r_ic = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    let lv = level(
        &cam,
        &r_ic,
        &Reading::new(3.0, -2.0).expect("reading"),
        None,
        None,
    )
    .expect("level");
    let map = WarpMap::correction(&cam, &lv.h12, (w, h)).expect("map");
    let mut warper = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
    let tiles = warper.plan(&map, src.format).expect("plan");
    let gpu_out = warper
        .warp(&map, &src)
        .expect("a frame beyond the binding limit is processed");
    let cpu_out = warp_cpu(&map, &src).expect("cpu");
    eprintln!("{} tiles on {}", tiles.len(), ctx.describe());
    if warper.max_binding() < src.data.len() as u64 {
        assert!(tiles.len() > 1);
    }
    // Sample rows across every band: GPU and CPU agree to within one level of rounding.
    for y in (0..h).step_by(97) {
        let row = y as usize * w as usize * 8;
        for x in (0..w as usize * 8).step_by(2 * 131) {
            let g = u16::from_le_bytes([gpu_out.data[row + x], gpu_out.data[row + x + 1]]) as i32;
            let c = u16::from_le_bytes([cpu_out.data[row + x], cpu_out.data[row + x + 1]]) as i32;
            assert!((g - c).abs() <= 257, "row {y}, byte {x}: gpu {g} cpu {c}");
        }
    }
}

/// A case's name, camera, levelling homography and samples `[x_out, y_out, x_raw, y_raw]`.
type OpenCvLensCase = (String, Camera, Matrix3<f64>, Vec<[f64; 4]>);

/// The OpenCV cases of `tests/data/opencv_lens_reference.json` (`benches/opencv_lens_reference.py`):
/// per wide lens (radtan with 4, 5 and 8 coefficients, equidistant), its camera, a levelling `H` and
/// output pixels with the raw pixel OpenCV's `projectPoints` / `fisheye::projectPoints` gives their
/// rays.
fn opencv_lens_cases() -> Vec<OpenCvLensCase> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("data")
        .join("opencv_lens_reference.json");
    let text = std::fs::read_to_string(&path).expect("reference file");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let cases = v["cases"].as_array().expect("cases");
    cases
        .iter()
        .map(|c| {
            let cam = plumbline::io::camera_from_str(&c["camera"].to_string(), &path)
                .expect("reference camera");
            let h = &c["H"];
            let m = Matrix3::from_fn(|i, j| h[i][j].as_f64().expect("H entry"));
            let samples = c["samples"]
                .as_array()
                .expect("samples")
                .iter()
                .map(|s| [0, 1, 2, 3].map(|k| s[k].as_f64().expect("sample")))
                .collect();
            (
                c["name"].as_str().expect("name").to_string(),
                cam,
                m,
                samples,
            )
        })
        .collect()
}

/// Gray16 frames whose value is `RAMP_LEVELS_PER_PX * x + RAMP_OFFSET` (and the same in y): bilinear
/// sampling of a ramp returns the source coordinate, to half a level (0.005 px) after rounding.
const RAMP_LEVELS_PER_PX: f64 = 100.0;
/// Ramp value at coordinate 0 (0 stays "no source").
const RAMP_OFFSET: f64 = 1000.0;
/// Agreement of the warp's source coordinates with OpenCV's (issue 13), pixels.
const OPENCV_SOURCE_TOLERANCE_PX: f64 = 0.01;

fn ramp(w: u32, h: u32, along_x: bool) -> Image {
    let mut img = Image::new(w, h, PixelFormat::Gray16);
    for y in 0..h {
        for x in 0..w {
            let c = if along_x { x } else { y } as f64;
            let v = (RAMP_LEVELS_PER_PX * c + RAMP_OFFSET) as u16;
            let o = 2 * (y * w + x) as usize;
            img.data[o..o + 2].copy_from_slice(&v.to_le_bytes());
        }
    }
    img
}

/// The source coordinates a warp sampled, read back from its warped ramps.
fn ramp_sources(out_x: &Image, out_y: &Image, x: u32, y: u32) -> Option<Vector2<f64>> {
    let at = |img: &Image| {
        let o = 2 * (y * img.width + x) as usize;
        u16::from_le_bytes([img.data[o], img.data[o + 1]]) as f64
    };
    let (vx, vy) = (at(out_x), at(out_y));
    (vx > 0.0 && vy > 0.0).then(|| {
        Vector2::new(
            (vx - RAMP_OFFSET) / RAMP_LEVELS_PER_PX,
            (vy - RAMP_OFFSET) / RAMP_LEVELS_PER_PX,
        )
    })
}

#[test]
fn the_warp_sources_agree_with_opencv_for_every_model() {
    let gpu_ctx = gpu();
    for (name, cam, h12, samples) in opencv_lens_cases() {
        let (w, h) = (cam.width, cam.height);
        let map = WarpMap::correction(&cam, &h12, (w, h)).expect("map");
        let (rx, ry) = (ramp(w, h, true), ramp(w, h, false));
        let mut outputs = vec![(
            "cpu".to_string(),
            warp_cpu(&map, &rx).expect("cpu"),
            warp_cpu(&map, &ry).expect("cpu"),
        )];
        if let Some(ctx) = &gpu_ctx {
            let mut warper = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
            outputs.push((
                format!("gpu ({})", ctx.describe()),
                warper.warp(&map, &rx).expect("gpu"),
                warper.warp(&map, &ry).expect("gpu"),
            ));
        }
        // The f64 map first, then each backend's sampled coordinates.
        let mut worst_f64: f64 = 0.0;
        for s in &samples {
            let want = Vector2::new(s[2], s[3]);
            let got = map.source(s[0], s[1]).expect("the f64 map has a source");
            worst_f64 = worst_f64.max((got - want).norm());
        }
        assert!(
            worst_f64 < 1e-6,
            "{name}: f64 map vs OpenCV {worst_f64:e} px"
        );
        for (backend, ox, oy) in &outputs {
            let mut worst: f64 = 0.0;
            for s in &samples {
                let want = Vector2::new(s[2], s[3]);
                let got = ramp_sources(ox, oy, s[0] as u32, s[1] as u32)
                    .unwrap_or_else(|| panic!("{name} {backend}: no source at {s:?}"));
                worst = worst.max((got - want).norm());
            }
            eprintln!(
                "{name} {backend}: {} samples, worst {worst:.4} px (f64 map {worst_f64:.1e} px)",
                samples.len()
            );
            assert!(
                worst <= OPENCV_SOURCE_TOLERANCE_PX,
                "{name} {backend}: source coordinates {worst} px from OpenCV's"
            );
        }
    }
}

/// Mean absolute difference from OpenCV's undistortion of the same frame, levels (issue 13).
const OPENCV_UNDISTORT_MEAN_LEVELS: f64 = 0.5;

#[test]
fn undistorting_with_the_imported_left_camera_matches_opencv() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = crate::util::TempDir::new("left-undistort");
    crate::util::Cmd::import_camera(
        dir.path(),
        root.join("assets/opencv/left.yml"),
        dir.join("left.json"),
    )
    .ok();
    let cam = plumbline::io::read_camera(&dir.join("left.json")).expect("imported camera");
    assert_eq!(cam.distortion.name(), "radtan", "kept exactly, not fitted");
    let frame =
        plumbline::image::read_image(&root.join("assets/chessboard/left01.jpg")).expect("frame");
    let frame = if frame.format == PixelFormat::Gray8 {
        frame
    } else {
        plumbline::detect::to_gray8(&frame)
    };
    let want =
        plumbline::image::read_image(&root.join("assets/opencv/left01_undistorted_opencv.png"))
            .expect("OpenCV's undistortion (benches/opencv_undistort_reference.py)");
    // An identity levelling: the output is the undistorted frame with the same K.
    let map =
        WarpMap::correction(&cam, &Matrix3::identity(), (cam.width, cam.height)).expect("map");
    let mut outputs = vec![("cpu".to_string(), warp_cpu(&map, &frame).expect("cpu"))];
    if let Some(ctx) = gpu() {
        let mut warper = GpuWarper::new(&ctx.device, &ctx.queue).expect("warper");
        outputs.push((ctx.describe(), warper.warp(&map, &frame).expect("gpu")));
    }
    for (backend, got) in outputs {
        // Pixels both sides sample (each leaves those without a source at 0).
        let (mut sum, mut n, mut worst) = (0.0, 0usize, 0u8);
        for (a, b) in got.data.iter().zip(&want.data) {
            if *a > 0 && *b > 0 {
                let d = a.abs_diff(*b);
                sum += d as f64;
                worst = worst.max(d);
                n += 1;
            }
        }
        let mean = sum / n as f64;
        eprintln!("{backend}: mean {mean:.3} levels, largest {worst} over {n} pixels");
        assert!(n > 280_000, "{backend}: only {n} pixels compared");
        assert!(
            mean <= OPENCV_UNDISTORT_MEAN_LEVELS,
            "{backend}: mean difference {mean} levels from OpenCV's undistortion"
        );
    }
}

/// A camera turned 100° about its vertical axis (`H = K_out R K^-1`, det 1) sees part of the input
/// in front of it and leaves the input's centre behind. The sign as given says which part: the map
/// keeps it (it used to be flipped to put the centre in front, drawing the mirrored part behind
/// the camera and none of the part in front). Every output pixel with a source is one whose ray
/// through `H` as given lies in front (w > 0), and there are some; a homography that puts the whole
/// input behind (`-H` of one in front) is flipped.
#[test]
fn a_camera_turned_past_a_right_angle_sees_what_is_in_front() {
    use plumbline::geometry::rotation::rot_y;
    let k = Matrix3::new(200.0, 0.0, 159.5, 0.0, 200.0, 119.5, 0.0, 0.0, 1.0);
    let k_out = Matrix3::new(200.0, 0.0, 999.5, 0.0, 200.0, 119.5, 0.0, 0.0, 1.0);
    let h = k_out * rot_y(100f64.to_radians()) * k.try_inverse().expect("K");
    let centre = h * Vector3::new(159.5, 119.5, 1.0);
    assert!(centre.z < 0.0, "the input's centre lies behind");
    let inv = h.try_inverse().expect("H");
    for given in [h, -h] {
        let map = WarpMap::homography(&given, (320, 240), (2000, 240)).expect("map");
        assert!(map.shows_input());
        let (mut shown, mut wrong) = (0, 0);
        for y in 0..240 {
            for x in 0..2000 {
                if map.source(x as f64, y as f64).is_some() {
                    shown += 1;
                    let q = inv * Vector3::new(x as f64, y as f64, 1.0);
                    // The input point's w through H (the positive-signed one) is in front.
                    let w = (h * q).z / q.z;
                    wrong += usize::from(w <= 0.0);
                }
            }
        }
        let what = if given == h { "H" } else { "-H" };
        assert!(shown > 100_000, "{what}: {shown} pixels shown");
        if given == h {
            assert_eq!(
                wrong, 0,
                "{what}: {wrong} of {shown} pixels behind the camera"
            );
        }
    }
}

/// Whether a map shows any input is exact: for tiny views (a 64 x 48 frame shrunk 1000-fold, put
/// at random places, on and between pixel centres) on outputs whose sides are not multiples of the
/// valid-fraction grid, `WarpMap::shows_input` agrees with a scan of every output pixel (its grid's
/// points between pixel centres found a source where no pixel had one, and the frame was written
/// black).
#[test]
fn shows_input_agrees_with_every_pixel_for_tiny_views() {
    let mut rng = Rng::new(37);
    let (mut shown, mut hidden) = (0, 0);
    for k in 0..200 {
        let (w, h) = if k % 2 == 0 { (64, 48) } else { (100, 75) };
        // Half the views with a corner on a pixel centre, half anywhere.
        let on = k % 4 < 2;
        let at = |rng: &mut Rng, side: u32| {
            (rng.uniform() * (side as f64 - 2.0)).floor() + if on { 0.0 } else { rng.uniform() }
        };
        let (x, y) = (at(&mut rng, w), at(&mut rng, h));
        let hm = Matrix3::new(0.001, 0.0, x, 0.0, 0.001, y, 0.0, 0.0, 1.0);
        let map = WarpMap::homography(&hm, (64, 48), (w, h)).expect("map");
        let any = (0..h).any(|py| (0..w).any(|px| map.source(px as f64, py as f64).is_some()));
        assert_eq!(map.shows_input(), any, "view at ({x}, {y}) on {w}x{h}");
        if any {
            shown += 1;
        } else {
            hidden += 1;
        }
    }
    assert!(shown > 10 && hidden > 10, "{shown} shown, {hidden} hidden");
}
