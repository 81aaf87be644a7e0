//! Plumb-line detection on rendered street views with known truth (division distortion, blur,
//! noise, leaning poles as near-vertical clutter), the GPU kernels against their CPU twins (whole
//! frames and bands), and calibration from rendered images.
//!
//! Tolerances: pooled recall >= `MIN_RECALL` of the true plumb lines at least D long, pooled
//! precision >= `MIN_PRECISION`, median perpendicular endpoint error <= `MAX_ENDPOINT_PX`; the twins
//! find exactly the same edge pixels with the same Sobel gradients; their Hough accumulators hold the same number of votes
//! to `MAX_VOTE_COUNT_DIFF` and differ cell by cell in at most `MAX_VOTE_L1_DIFF` of the votes (f32
//! atan2 and fused multiply-adds may move a vote to the next bin); `calibrate` from 12 views recovers
//! `R_ic` within `MAX_CALIBRATION_ERROR_DEG`.

use std::path::Path;

use crate::util::gpu;
use nalgebra::{Matrix3, Vector2, Vector3};
use plumbline::detect::edgemap::{EdgeMap, EDGE_MAP_MAX_ERROR_PX};
use plumbline::detect::gpu::GpuDetector;
use plumbline::detect::gradient::edges_cpu;
use plumbline::detect::hough::{vote_cpu, vote_cpu_mapped, HoughParams, VoteSpace};
use plumbline::detect::score::score_detection;
use plumbline::detect::segments::GrayRows;
use plumbline::detect::{predicted_vanishing_point, DetectOptions, Detector, LazyCanvas};
use plumbline::geometry::rotation::{rot_x, rot_y, rot_z, rotation_angle_between};
use plumbline::geometry::{Camera, Distortion, Reading};
use plumbline::image::{Image, PixelFormat};
use plumbline::render::FacadeScene;
use plumbline::solve::{calibrate, ImageObservation, SolverOptions};
use plumbline::synth::{self, Rng};
use plumbline::warp::canvas::{plan_canvas, Canvas};
use plumbline::warp::{warp_cpu, WarpMap};
use plumbline::BackendChoice;

const MIN_RECALL: f64 = 0.90;
const MIN_PRECISION: f64 = 0.95;
const MAX_ENDPOINT_PX: f64 = 0.5;
const MAX_VOTE_COUNT_DIFF: f64 = 1e-3;
const MAX_VOTE_L1_DIFF: f64 = 5e-3;
/// Largest angle between a canvas line's normal and a raw normal of it taken through the edge map,
/// degrees (a fiftieth of the default vote gate).
const MAX_EDGE_MAP_ANGLE_DEG: f64 = 0.05;
const MAX_CALIBRATION_ERROR_DEG: f64 = 0.1;
/// Views in the detection statistics.
const VIEWS: usize = 8;

fn camera() -> Camera {
    synth::street_camera()
}

/// A mount a few degrees off the nominal one (camera z along north, y down).
fn mount() -> Matrix3<f64> {
    rot_z(2.0f64.to_radians())
        * rot_y((-1.5f64).to_radians())
        * rot_x(1.0f64.to_radians())
        * synth::system1_nominal_mount()
}

fn view(i: usize) -> (FacadeScene, Reading, Image) {
    view_with(&camera(), i)
}

fn view_with(cam: &Camera, i: usize) -> (FacadeScene, Reading, Image) {
    let scene = FacadeScene::street(1000 + i as u64);
    let reading = synth::system1_readings()[i % 12];
    let img = scene
        .render(cam, &mount(), &reading, PixelFormat::Gray8, i as u64)
        .expect("render");
    (scene, reading, img)
}

fn detection_statistics(backend: BackendChoice, predicted: bool) {
    statistics_with(&camera(), VIEWS, backend, predicted);
}

/// The street camera with a wider lens of each other model: radtan (OpenCV's standard model, 5
/// coefficients; and the rational one, 8) and equidistant.
fn street_lenses() -> Vec<Camera> {
    let base = camera();
    [
        Distortion::radtan(&[-0.2, 0.1, 0.001, -0.0005, -0.02]).expect("radtan"),
        Distortion::radtan(&[1.2, 0.3, 0.001, -0.0005, 0.01, 1.4, 0.5, 0.03]).expect("radtan8"),
        Distortion::Equidistant {
            coefficients: [-0.02, 0.03, -0.01, 0.002],
        },
    ]
    .into_iter()
    .map(|distortion| {
        let cam = Camera {
            fx: 800.0,
            fy: 800.0,
            distortion,
            ..base
        };
        cam.validate("street lens").expect("valid lens");
        cam
    })
    .collect()
}

/// (The predicted mode differs from the free one only after undistortion, which the free mode
/// covers; both are run on the division camera above.)
#[test]
fn detection_meets_its_thresholds_with_every_lens_model() {
    for cam in street_lenses() {
        eprintln!("{:?}", cam.distortion);
        statistics_with(&cam, 3, BackendChoice::Cpu, false);
    }
}

fn statistics_with(cam: &Camera, views: usize, backend: BackendChoice, predicted: bool) {
    let cam = *cam;
    let options = DetectOptions::default();
    let mut det = match Detector::new(cam, options.clone(), backend) {
        Ok(d) => d,
        Err(e) if backend == BackendChoice::Gpu && gpu().is_none() => {
            eprintln!("skipping: {e}");
            return;
        }
        Err(e) => panic!("{e}"),
    };
    let (mut wanted, mut found, mut detected, mut matched) = (0, 0, 0, 0);
    let mut medians = Vec::new();
    for i in 0..views {
        let (scene, reading, img) = view_with(&cam, i);
        let truth = scene
            .plumb_lines(&cam, &mount(), &reading, 1.0)
            .expect("truth");
        let vp =
            predicted.then(|| predicted_vanishing_point(&cam, &mount(), &reading).expect("vp"));
        let d = det.detect(&img, vp).expect("detect");
        let s = score_detection(&cam, &d.plumb_lines(), &truth, options.min_length_px);
        eprintln!("view {i}: {s:?}");
        wanted += s.counts[0];
        found += s.counts[1];
        detected += s.counts[2];
        matched += s.counts[3];
        medians.push(s.median_endpoint_px);
    }
    // The leaning poles' edges are near vertical: precision below keeps them out of the kept lines;
    // `the_consensus_rejects_leaning_poles` checks that they are found and rejected.
    let recall = found as f64 / wanted as f64;
    let precision = matched as f64 / detected as f64;
    medians.sort_by(f64::total_cmp);
    let median = medians[medians.len() / 2];
    eprintln!("{backend:?} predicted={predicted}: recall {recall:.3} precision {precision:.3} endpoint {median:.3} px");
    assert!(
        wanted > 100,
        "too few true lines ({wanted}) for a statistic"
    );
    assert!(recall >= MIN_RECALL, "recall {recall}");
    assert!(precision >= MIN_PRECISION, "precision {precision}");
    assert!(
        median <= MAX_ENDPOINT_PX,
        "median endpoint error {median} px"
    );
}

#[test]
fn cpu_detection_finds_the_plumb_lines_of_rendered_views() {
    detection_statistics(BackendChoice::Cpu, false);
}

#[test]
fn cpu_detection_about_the_predicted_vanishing_point() {
    detection_statistics(BackendChoice::Cpu, true);
}

#[test]
fn gpu_detection_finds_the_plumb_lines_of_rendered_views() {
    detection_statistics(BackendChoice::Gpu, false);
}

#[test]
fn the_consensus_rejects_leaning_poles() {
    // A scene whose poles stand in plain view: their long near-vertical edges must be found and
    // rejected, never kept.
    let cam = camera();
    let reading = Reading::new(1.0, -2.0).expect("reading");
    let mut scene = FacadeScene::street(7);
    for (k, p) in scene.poles.iter_mut().enumerate() {
        p.base = Vector3::new(-3.0 + 6.0 * k as f64, 10.0, scene.ground_z);
        p.size = (40.0, 0.5);
    }
    let img = scene
        .render(&cam, &mount(), &reading, PixelFormat::Gray8, 1)
        .expect("render");
    let truth = scene
        .plumb_lines(&cam, &mount(), &reading, 1.0)
        .expect("truth");
    let mut det =
        Detector::new(cam, DetectOptions::default(), BackendChoice::Cpu).expect("detector");
    let d = det.detect(&img, None).expect("detect");
    let rejected: Vec<[f64; 4]> = d.lines.iter().filter(|l| !l.plumb).map(|l| l.raw).collect();
    let long_rejected = rejected
        .iter()
        .filter(|l| ((l[2] - l[0]).powi(2) + (l[3] - l[1]).powi(2)).sqrt() > 200.0)
        .count();
    assert!(
        long_rejected >= 2,
        "the poles' edges should be found and rejected: {rejected:?}"
    );
    let s = score_detection(&cam, &d.plumb_lines(), &truth, 60.0);
    assert_eq!(s.counts[2], s.counts[3], "a kept line is not plumb: {s:?}");
}

/// The detection canvas of `cam` (undistorted pixel -> canvas) and its size.
fn fit_canvas(cam: &Camera) -> (Matrix3<f64>, (u32, u32)) {
    plan_canvas(cam, &Matrix3::identity(), Canvas::Fit).expect("canvas")
}

#[test]
fn the_edge_map_follows_the_exact_undistortion_for_every_lens_model() {
    let mut cams = vec![camera(), synth::system1_camera(true)];
    cams.extend(street_lenses());
    for cam in cams {
        let (canvas, _) = fit_canvas(&cam);
        let map = EdgeMap::new(&cam, &canvas).expect("edge map");
        let to_canvas = |p: Vector2<f64>| {
            let u = cam.undistort_pixel(&p);
            let q = canvas * Vector3::new(u.x, u.y, 1.0);
            Vector2::new(q.x / q.z, q.y / q.z)
        };
        let mut rng = Rng::new(11);
        let (mut worst_px, mut worst_deg) = (0.0f64, 0.0f64);
        for _ in 0..20_000 {
            let p = Vector2::new(
                rng.range(1.0, cam.width as f64 - 2.0),
                rng.range(1.0, cam.height as f64 - 2.0),
            );
            // A raw curve through p with tangent t and normal n: its image in the canvas runs
            // along J t there, and the mapped normal must be perpendicular to that.
            let a = rng.range(0.0, std::f64::consts::PI);
            let t = Vector2::new(a.cos(), a.sin());
            let along = (to_canvas(p + t * 1e-3) - to_canvas(p - t * 1e-3)) / 2e-3;
            let e = map.map(p.x as f32, p.y as f32, -t.y as f32, t.x as f32);
            let exact = to_canvas(p);
            worst_px = worst_px.max((Vector2::new(e.x as f64, e.y as f64) - exact).norm());
            let g = Vector2::new(e.gx as f64, e.gy as f64);
            let off = (g.dot(&along) / (g.norm() * along.norm())).asin().abs();
            worst_deg = worst_deg.max(off.to_degrees());
        }
        eprintln!(
            "{:?}: nodes {:?}, position {worst_px:.4} px, normal {worst_deg:.4} deg",
            cam.distortion, map.nodes
        );
        assert!(worst_px <= EDGE_MAP_MAX_ERROR_PX, "{worst_px} px");
        assert!(worst_deg <= MAX_EDGE_MAP_ANGLE_DEG, "{worst_deg} deg");
    }
}

#[test]
fn the_lazy_canvas_holds_the_whole_frame_warps_pixels() {
    for cam in [camera(), street_lenses()[1]] {
        let (_, _, img) = view_with(&cam, 1);
        let (canvas, size) = fit_canvas(&cam);
        let map = WarpMap::correction(&cam, &canvas, size).expect("map");
        let whole = warp_cpu(&map, &img).expect("warp");
        let lazy = LazyCanvas::new(&map, img.view()).expect("lazy canvas");
        let (w, h) = (size.0 as usize, size.1 as usize);
        let mut rng = Rng::new(5);
        let mut got = [0u8; 200];
        for _ in 0..3_000 {
            let y = (rng.uniform() * h as f64) as usize % h;
            let x0 = (rng.uniform() * w as f64) as usize % w;
            let n = (1 + (rng.uniform() * 199.0) as usize).min(w - x0);
            lazy.row_into(y, x0, &mut got[..n]);
            assert_eq!(
                &got[..n],
                &whole.data[y * w + x0..y * w + x0 + n],
                "row {y} from {x0}"
            );
        }
        // Rows read at random touch most tiles; a band of rows far fewer.
        let band = LazyCanvas::new(&map, img.view()).expect("lazy canvas");
        for y in 100..140 {
            band.row_into(y, 300, &mut got[..10]);
        }
        assert_eq!(
            band.tiles_made(),
            6,
            "rows 100..140 at x 300..310: 6 tiles tall, 1 wide"
        );
    }
}

#[test]
fn gpu_edges_and_votes_match_their_cpu_twins() {
    let Some(ctx) = gpu() else { return };
    let (_, reading, img) = view(3);
    let (w, h) = (img.width, img.height);
    let o = DetectOptions::default();
    let gate = o.gate();
    let vp = predicted_vanishing_point(&camera(), &mount(), &reading).expect("vp");
    // The raw edges voting in the undistorted canvas, as detection runs them, and the same edges
    // voting where they are.
    let (canvas, (cw, ch)) = fit_canvas(&camera());
    let edge_map = EdgeMap::new(&camera(), &canvas).expect("edge map");
    let cvp = canvas * vp;
    for (space, map) in [
        (
            VoteSpace::rho_theta(w, h, gate.band, o.theta_step_deg.to_radians() as f32, 1.0),
            None,
        ),
        (VoteSpace::pencil(w, h, [vp.x, vp.y, vp.z], 0.5), None),
        (
            VoteSpace::rho_theta(cw, ch, gate.band, o.theta_step_deg.to_radians() as f32, 1.0),
            Some(&edge_map),
        ),
        (
            VoteSpace::pencil(cw, ch, [cvp.x, cvp.y, cvp.z], 0.5),
            Some(&edge_map),
        ),
    ] {
        let mut p = HoughParams::new(&space, &gate, w, h);
        if let Some(m) = map {
            p = p.with_map(m);
        }
        let cpu_edges = edges_cpu(&img.data, w as usize, h as usize, &p);
        assert!(
            cpu_edges.len() > 2_000,
            "too few edges ({}) for a comparison",
            cpu_edges.len()
        );
        let table = space.theta_table();
        let want = vote_cpu_mapped(&cpu_edges, &img.data, &p, &table, space.cells(), map);
        // Whole frame, then in bands of about 100 rows.
        for banded in [false, true] {
            let options = plumbline::detect::gpu::GpuDetectorOptions {
                max_binding_bytes: banded.then(|| (w as u64).div_ceil(2) * 8 * 100),
            };
            let mut kernels =
                GpuDetector::with_options(&ctx.device, &ctx.queue, options).expect("kernels");
            if banded {
                assert!(kernels.band_rows(w, h) < h / 4);
            }
            let mut gpu_edges = kernels.edges(&img.data, w, h, &p).expect("gpu edges");
            gpu_edges.sort_by_key(|e| ((e[0] >> 16), e[0] & 0xffff));
            assert_eq!(
                cpu_edges, gpu_edges,
                "edge pixels differ (banded: {banded})"
            );
            let got = kernels
                .vote_mapped(&img.data, w, h, &p, &table, space.cells(), map)
                .expect("gpu votes");
            let total: u64 = want.iter().map(|&v| v as u64).sum();
            let got_total: u64 = got.iter().map(|&v| v as u64).sum();
            let l1: u64 = want
                .iter()
                .zip(&got)
                .map(|(&a, &b)| (a as i64 - b as i64).unsigned_abs())
                .sum();
            eprintln!(
                "{space:?} (mapped: {}): cpu {total} votes, gpu {got_total}, L1 {l1}",
                map.is_some()
            );
            assert!(total > 2_000, "too few votes for a comparison");
            assert!(
                (total as f64 - got_total as f64).abs() <= MAX_VOTE_COUNT_DIFF * total as f64,
                "vote totals differ: {total} vs {got_total}"
            );
            assert!(
                l1 as f64 <= MAX_VOTE_L1_DIFF * total as f64,
                "accumulators differ by {l1} of {total}"
            );
        }
    }
}

#[test]
fn calibration_from_twelve_rendered_views_recovers_r_ic() {
    let cam = camera();
    let mut det =
        Detector::new(cam, DetectOptions::default(), BackendChoice::Cpu).expect("detector");
    let mut first = Vec::new();
    let mut views = Vec::new();
    for i in 0..12 {
        let (_, reading, img) = view(i);
        let d = det.detect(&img, None).expect("detect");
        first.push(ImageObservation {
            name: format!("view{i}"),
            reading,
            lines: d.plumb_lines(),
        });
        views.push((reading, img));
    }
    let cal = calibrate(&cam, &first, &SolverOptions::default()).expect("first round");
    let err1 = rotation_angle_between(&cal.r_ic, &mount()).to_degrees();
    // Second round about the predicted vanishing points.
    let second: Vec<ImageObservation> = views
        .iter()
        .enumerate()
        .map(|(i, (reading, img))| {
            let vp = predicted_vanishing_point(&cam, &cal.r_ic, reading).expect("vp");
            ImageObservation {
                name: format!("view{i}"),
                reading: *reading,
                lines: det.detect(img, Some(vp)).expect("detect").plumb_lines(),
            }
        })
        .collect();
    let cal2 = calibrate(&cam, &second, &SolverOptions::default()).expect("second round");
    let err2 = rotation_angle_between(&cal2.r_ic, &mount()).to_degrees();
    eprintln!(
        "errors: first round {err1:.4}°, second {err2:.4}° ({} lines)",
        cal2.lines_used
    );
    assert!(
        err1 < MAX_CALIBRATION_ERROR_DEG,
        "first round error {err1}°"
    );
    assert!(
        err2 < MAX_CALIBRATION_ERROR_DEG,
        "second round error {err2}°"
    );
}

#[test]
fn detection_refuses_a_frame_of_the_wrong_size() {
    let mut det =
        Detector::new(camera(), DetectOptions::default(), BackendChoice::Cpu).expect("detector");
    let err = det
        .detect(&Image::new(640, 480, PixelFormat::Gray8), None)
        .unwrap_err();
    assert!(err.to_string().contains("640x480"), "{err}");
}

#[test]
fn a_small_minimum_length_keeps_no_pixel_long_segments() {
    // The corner allowance stands in for at most a quarter of the minimum: with 4 px asked, no
    // segment under 3 px (a pixel or two has no direction) is reported, plumb or not.
    const MIN_PX: f64 = 4.0;
    let (_, _, img) = view(0);
    let o = DetectOptions {
        min_length_px: MIN_PX,
        ..DetectOptions::default()
    };
    let mut det = Detector::new(camera(), o, BackendChoice::Cpu).expect("detector");
    let d = det.detect(&img, None).expect("detect");
    assert!(!d.lines.is_empty());
    let shortest = d
        .lines
        .iter()
        .map(|l| l.segment.length())
        .fold(f64::INFINITY, f64::min);
    assert!(
        shortest >= 0.75 * MIN_PX,
        "a {shortest:.2} px segment kept with a {MIN_PX} px minimum"
    );
}

#[test]
fn bad_detection_options_are_named() {
    // The library names the options field and speaks of the value; it never names a CLI flag.
    for (o, field, text) in [
        (
            DetectOptions {
                min_length_px: 0.0,
                ..DetectOptions::default()
            },
            "min_length_px",
            "minimum line length must be > 0, got 0",
        ),
        (
            DetectOptions {
                min_length_px: 1.0,
                ..DetectOptions::default()
            },
            "min_length_px",
            "minimum line length must be at least 4 px (a shorter segment has no direction to speak of, and calibration takes no line under 2 px), got 1",
        ),
        (
            DetectOptions {
                min_length_px: f64::NAN,
                ..DetectOptions::default()
            },
            "min_length_px",
            "minimum line length must be a finite number > 0, got NaN",
        ),
        (
            DetectOptions {
                band_deg: 75.0,
                ..DetectOptions::default()
            },
            "band_deg",
            "vertical band must be below 60 degrees, got 75",
        ),
        (
            DetectOptions {
                search_px: 31.0,
                ..DetectOptions::default()
            },
            "search_px",
            "edge search half-width must be at most 30 px, got 31",
        ),
        (
            DetectOptions {
                weak_edge_fraction: 1.5,
                ..DetectOptions::default()
            },
            "weak_edge_fraction",
            "weak edge fraction must be at most 1, got 1.5",
        ),
        (
            DetectOptions {
                weak_edge_fraction: f64::NAN,
                ..DetectOptions::default()
            },
            "weak_edge_fraction",
            "weak edge fraction must be a finite number > 0, got NaN",
        ),
    ] {
        let err = Detector::new(camera(), o, BackendChoice::Cpu)
            .err()
            .expect("refused");
        assert!(
            matches!(&err, plumbline::Error::Setting { field: f, .. } if *f == field),
            "{err:?}"
        );
        assert_eq!(err.to_string(), text);
    }
}

/// Issue 12's strongly tilted views (`FacadeScene::slanted_street`, `synth::slanted_reading`,
/// `synth::slant_camera`): the scenes list their true plumb
/// segments, slanting 5-15 degrees and converging; every window of a column gives its own collinear
/// segment, separated by gaps; the sky gradient crosses every facade's level along its sides. The
/// detection thresholds on them: `slanted_views_meet_the_detection_thresholds`.
#[test]
fn slanted_views_list_their_truth() {
    use nalgebra::{Vector2, Vector3};
    let r_ic = synth::system1_nominal_mount();
    for seed in 1200..1204u64 {
        let camera = synth::slant_camera(seed % 2 == 1);
        assert_eq!((camera.width, camera.height), (2048, 1536));
        let scene = FacadeScene::slanted_street(seed);
        let reading = synth::slanted_reading(seed).expect("reading");
        let truth = scene
            .plumb_lines(&camera, &r_ic, &reading, 5.0)
            .expect("truth");
        let und = |l: &[f64; 4]| {
            (
                camera.undistort_pixel(&Vector2::new(l[0], l[1])),
                camera.undistort_pixel(&Vector2::new(l[2], l[3])),
            )
        };
        let long: Vec<_> = truth
            .iter()
            .map(und)
            .filter(|(a, b)| (b - a).norm() >= 115.0)
            .collect();
        assert!(long.len() >= 20, "seed {seed}: {} long lines", long.len());
        // Slants from the image vertical, and convergence: they all pass through the predicted
        // vanishing point.
        let vp = predicted_vanishing_point(&camera, &r_ic, &reading).expect("vp");
        let slants: Vec<f64> = long
            .iter()
            .map(|(a, b)| {
                let d = if b.y > a.y { b - a } else { a - b };
                d.x.atan2(d.y).to_degrees().abs()
            })
            .collect();
        let max = slants.iter().copied().fold(0.0, f64::max);
        let min = slants.iter().copied().fold(90.0, f64::min);
        assert!(
            (5.0..=15.5).contains(&max) && max - min >= 3.0,
            "seed {seed}: slants {min:.1}-{max:.1}"
        );
        for (a, b) in &long {
            let l = Vector3::new(a.x, a.y, 1.0).cross(&Vector3::new(b.x, b.y, 1.0));
            let dist = l.dot(&vp).abs() / (l.x.hypot(l.y) * vp.z.abs().max(1e-12));
            assert!(
                dist < 0.5 || vp.z.abs() < 1e-9,
                "seed {seed}: a plumb line misses the vanishing point by {dist:.2} px"
            );
        }
        // Window columns: runs of at least three collinear segments with gaps between them.
        let mut longest_column = 0;
        for (a, b) in &long {
            let n = Vector2::new(b.y - a.y, a.x - b.x).normalize();
            let mut spans: Vec<(f64, f64)> = truth
                .iter()
                .map(und)
                .filter(|(p, q)| n.dot(&(p - a)).abs() < 0.3 && n.dot(&(q - a)).abs() < 0.3)
                .map(|(p, q)| (p.y.min(q.y), p.y.max(q.y)))
                .collect();
            spans.sort_by(|x, y| x.0.total_cmp(&y.0));
            let disjoint = spans.windows(2).all(|w| w[1].0 > w[0].1 + 2.0);
            if disjoint {
                longest_column = longest_column.max(spans.len());
            }
        }
        assert!(
            longest_column >= 3,
            "seed {seed}: column of {longest_column}"
        );
        // The sky crosses each facade's level between its foot and its top.
        let sky = scene.sky.expect("a sky gradient");
        for f in &scene.facades {
            let cross = sky.elevation_of(f.levels.0).expect("crossing");
            let top = f.origin + Vector3::new(0.0, 0.0, f.size.1);
            let top_elev = top.z.atan2(top.x.hypot(top.y)).to_degrees();
            assert!(
                cross > 0.0 && cross < top_elev,
                "seed {seed}: {cross} {top_elev}"
            );
            let below = scene.sky_level(&Vector3::new(top.x, top.y, 0.01));
            assert!(below < f.levels.0 && scene.sky_level(&top) > f.levels.0);
        }
    }
    // The existing street views keep their uniform sky (their assets are unchanged).
    assert!(FacadeScene::street(100).sky.is_none());
}

/// Length of each edge of the plain slant test, pixels.
const PLAIN_EDGE_PX: f64 = 300.0;
/// Bars of the plain slant test (each has two long edges).
const PLAIN_BARS: usize = 6;
/// Width of a bar across its edges, pixels.
const PLAIN_BAR_PX: f64 = 30.0;

/// A long edge of the plain slant test: its top and its unit direction, pixels.
type PlainEdge = (Vector2<f64>, Vector2<f64>);

/// The plain slant test's image: six dark bars on a bright ground, each `PLAIN_EDGE_PX` long and
/// slanted `slant_deg` from the image vertical, antialiased by 4x4 supersampling; and their long
/// edges as lines `(top, unit direction)`.
fn slanted_bars(cam: &Camera, slant_deg: f64) -> (Image, Vec<PlainEdge>) {
    use nalgebra::Vector2;
    let s = slant_deg.to_radians();
    let dir = Vector2::new(s.sin(), s.cos());
    let normal = Vector2::new(s.cos(), -s.sin());
    // Tops spread across the frame, rows staggered, at fractional positions.
    let tops: Vec<Vector2<f64>> = (0..PLAIN_BARS)
        .map(|k| {
            Vector2::new(
                90.3 + 150.0 * k as f64 + 0.37 * k as f64,
                120.6 + 41.7 * (k % 3) as f64,
            )
        })
        .collect();
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut img = Image::new(cam.width, cam.height, PixelFormat::Gray8);
    for y in 0..h {
        for x in 0..w {
            let mut dark = 0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let p = Vector2::new(
                        x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5,
                        y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5,
                    );
                    let inside = tops.iter().any(|t| {
                        let (a, u) = ((p - t).dot(&dir), (p - t).dot(&normal));
                        (0.0..=PLAIN_EDGE_PX).contains(&a) && (0.0..=PLAIN_BAR_PX).contains(&u)
                    });
                    dark += inside as u32;
                }
            }
            img.data[y * w + x] = (200 - (140 * dark + 8) / 16) as u8;
        }
    }
    let edges = tops
        .iter()
        .flat_map(|t| [(*t, dir), (t + normal * PLAIN_BAR_PX, dir)])
        .collect();
    (img, edges)
}

/// Issue 12: every 300 px edge of the plain slant test is found at every slant, at D = 100 and at
/// D = 280 (where 112 votes make a peak), in both vote spaces and on both backends. Before the
/// orientation was summed over five rows and the votes cast at sub-pixel positions, a 3 degree
/// staircase's 3x3 Sobel angles fell 2-4 degrees off the normal, outside the 2.5 degree gate, and at
/// D = 280 none of the 12 edges was found.
#[test]
fn slanted_plumb_edges_are_found_at_every_slant() {
    use nalgebra::Vector2;
    let cam =
        Camera::new(1024, 768, 1100.0, 1100.0, 515.3, 381.7, Distortion::None).expect("camera");
    let slants = [0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 16.0];
    let mut failures = Vec::new();
    let backends = [BackendChoice::Cpu, BackendChoice::Gpu];
    for (backend, d_px) in backends.into_iter().flat_map(|b| [(b, 100.0), (b, 280.0)]) {
        if backend == BackendChoice::Gpu && gpu().is_none() {
            continue;
        }
        let options = DetectOptions {
            min_length_px: d_px,
            ..DetectOptions::default()
        };
        let mut det = Detector::new(cam, options.clone(), backend).expect("detector");
        for slant in slants {
            let (img, edges) = slanted_bars(&cam, slant);
            // The pencil mode about the bars' vanishing point (at infinity along them) as well.
            let dir = edges[0].1;
            let pencil = det
                .detect(&img, Some(Vector3::new(dir.x, dir.y, 0.0)))
                .expect("detect");
            let d = det.detect(&img, None).expect("detect");
            let found_in = |d: &plumbline::detect::Detection| {
                edges
                    .iter()
                    .filter(|(top, dir)| {
                        let off = |p: Vector2<f64>| ((p - top).perp(dir)).abs();
                        d.lines.iter().any(|l| {
                            let (a, b) = (
                                Vector2::new(l.raw[0], l.raw[1]),
                                Vector2::new(l.raw[2], l.raw[3]),
                            );
                            off(a) <= 1.5 && off(b) <= 1.5 && (a - b).norm() >= 0.9 * PLAIN_EDGE_PX
                        })
                    })
                    .count()
            };
            let (found, found_pencil) = (found_in(&d), found_in(&pencil));
            // What the accumulator holds near each true line against the peak threshold.
            let (w, h) = (img.width, img.height);
            let space = VoteSpace::rho_theta(
                w,
                h,
                options.band_deg.to_radians() as f32,
                options.theta_step_deg.to_radians() as f32,
                options.rho_step_px as f32,
            );
            let gate = options.gate();
            let p = HoughParams::new(&space, &gate, w, h);
            let acc = vote_cpu(
                &edges_cpu(&img.data, w as usize, h as usize, &p),
                &img.data,
                &p,
                &space.theta_table(),
                space.cells(),
            );
            let max_near: Vec<u32> = edges
                .iter()
                .map(|(top, dir)| {
                    let n = Vector2::new(dir.y, -dir.x);
                    let theta = n.y.atan2(n.x) as f32;
                    let t0 = ((theta - p.theta_min) / p.theta_step).round() as i64;
                    let mut best = 0;
                    for t in (t0 - 3).max(0)..=(t0 + 3).min(p.thetas as i64 - 1) {
                        let th = p.theta_min as f64 + t as f64 * p.theta_step as f64;
                        let rho =
                            (top.x - p.cx as f64) * th.cos() + (top.y - p.cy as f64) * th.sin();
                        let r0 = ((rho - p.rho_min as f64) / p.rho_step as f64).floor() as i64;
                        for r in r0 - 2..=r0 + 2 {
                            best = best.max(acc[(t * p.rhos as i64 + r) as usize]);
                        }
                    }
                    best
                })
                .collect();
            eprintln!(
                "{backend:?} D {d_px} slant {slant:>4}: {found}/{} edges found ({found_pencil} about the vanishing point), max votes near each {max_near:?}, peak threshold {}",
                edges.len(),
                (options.min_length_px * options.peak_vote_fraction) as u32
            );
            if found != edges.len() || found_pencil != edges.len() {
                failures.push((backend, d_px, slant, found, found_pencil));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "(backend, D, slant, edges found of {}, about the vanishing point): {failures:?}",
        2 * PLAIN_BARS
    );
}

/// Issue 12's thresholds on its rendered views: twelve strongly pitched and rolled views
/// (`FacadeScene::slanted_street`, lines slanting 3-15 degrees and converging, 2048 x 1536, half of
/// them with the wide `fx = 0.75 w`, division `lambda = -0.12`, a sky gradient crossing every facade's
/// level, window columns), D = 100 px: recall of the true plumb segments at least 15% longer than D,
/// precision and the median endpoint error, in both vote spaces and on both backends.
#[test]
fn slanted_views_meet_the_detection_thresholds() {
    const SLANT_VIEWS: u64 = 12;
    const SLANT_D_PX: f64 = 100.0;
    const SLANT_MIN_RECALL: f64 = 0.95;
    const SLANT_MIN_PRECISION: f64 = 0.98;
    const SLANT_MAX_ENDPOINT_PX: f64 = 0.3;
    let r_ic = synth::system1_nominal_mount();
    let options = DetectOptions {
        min_length_px: SLANT_D_PX,
        ..DetectOptions::default()
    };
    let mut backends = vec![BackendChoice::Cpu];
    if gpu().is_some() {
        backends.push(BackendChoice::Gpu);
    }
    // [backend][mode]: wanted, found, detected, matched; per-view medians.
    let mut totals = vec![[([0usize; 4], Vec::new()), ([0usize; 4], Vec::new())]; backends.len()];
    let mut detectors: Vec<[Detector; 2]> = backends
        .iter()
        .map(|&b| {
            [false, true].map(|wide| {
                Detector::new(synth::slant_camera(wide), options.clone(), b).expect("detector")
            })
        })
        .collect();
    for v in 0..SLANT_VIEWS {
        let wide = v % 2 == 1;
        let camera = synth::slant_camera(wide);
        let seed = 1200 + v;
        let scene = FacadeScene::slanted_street(seed);
        let reading = synth::slanted_reading(seed).expect("reading");
        let img = scene
            .render(&camera, &r_ic, &reading, PixelFormat::Gray8, seed)
            .expect("render");
        let truth = scene
            .plumb_lines(&camera, &r_ic, &reading, 5.0)
            .expect("truth");
        let vp = predicted_vanishing_point(&camera, &r_ic, &reading).expect("vp");
        for (bi, dets) in detectors.iter_mut().enumerate() {
            for (mi, predicted) in [None, Some(vp)].into_iter().enumerate() {
                let d = dets[wide as usize].detect(&img, predicted).expect("detect");
                let s = score_detection(&camera, &d.plumb_lines(), &truth, 1.15 * SLANT_D_PX);
                let (counts, medians) = &mut totals[bi][mi];
                counts.iter_mut().zip(s.counts).for_each(|(a, b)| *a += b);
                medians.push(s.median_endpoint_px);
            }
        }
    }
    let mut failures = Vec::new();
    for (bi, backend) in backends.iter().enumerate() {
        for (mi, mode) in ["rho-theta", "pencil"].into_iter().enumerate() {
            let (c, medians) = &mut totals[bi][mi];
            medians.sort_by(f64::total_cmp);
            let median = medians[medians.len() / 2];
            let recall = c[1] as f64 / c[0] as f64;
            let precision = c[3] as f64 / c[2] as f64;
            eprintln!(
                "{backend:?} {mode}: recall {recall:.3} ({}/{}) precision {precision:.3} ({}/{}) median endpoint {median:.3} px",
                c[1], c[0], c[3], c[2]
            );
            assert!(c[0] >= 300, "too few true lines ({}) for a statistic", c[0]);
            if recall < SLANT_MIN_RECALL
                || precision < SLANT_MIN_PRECISION
                || median > SLANT_MAX_ENDPOINT_PX
            {
                failures.push((*backend, mode, recall, precision, median));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "(backend, mode, recall, precision, median): {failures:?}"
    );
}

/// A painted region: its level and which points lie inside it.
type Region<'a> = (f64, &'a dyn Fn(Vector2<f64>) -> bool);

/// A gray image of `width` x `height` at `ground`, with the regions `inside` painted at their levels
/// (later ones over earlier ones), antialiased by 4x4 supersampling.
fn paint(
    width: u32,
    height: u32,
    ground: &dyn Fn(Vector2<f64>) -> f64,
    regions: &[Region],
) -> Image {
    let mut img = Image::new(width, height, PixelFormat::Gray8);
    for y in 0..height as usize {
        for x in 0..width as usize {
            let mut sum = 0.0;
            for s in 0..16 {
                let p = Vector2::new(
                    x as f64 + ((s % 4) as f64 + 0.5) / 4.0 - 0.5,
                    y as f64 + ((s / 4) as f64 + 0.5) / 4.0 - 0.5,
                );
                let level = regions
                    .iter()
                    .rev()
                    .find(|(_, inside)| inside(p))
                    .map_or_else(|| ground(p), |(l, _)| *l);
                sum += level;
            }
            img.data[y * width as usize + x] = (sum / 16.0).round().clamp(0.0, 255.0) as u8;
        }
    }
    img
}

/// The detected lines (raw endpoints, undistorted camera) lying along the line through `a` with unit
/// direction `dir`: within `tol` px of it at both ends, as (start, end) along it.
fn spans_along(
    d: &plumbline::detect::Detection,
    a: Vector2<f64>,
    dir: Vector2<f64>,
    tol: f64,
) -> Vec<(f64, f64)> {
    use nalgebra::Vector2;
    let mut spans: Vec<(f64, f64)> = d
        .lines
        .iter()
        .filter_map(|l| {
            let (p, q) = (
                Vector2::new(l.raw[0], l.raw[1]),
                Vector2::new(l.raw[2], l.raw[3]),
            );
            let off = |r: Vector2<f64>| (r - a).perp(&dir).abs();
            (off(p) <= tol && off(q) <= tol).then(|| {
                let (s, t) = ((p - a).dot(&dir), (q - a).dot(&dir));
                (s.min(t), s.max(t))
            })
        })
        .collect();
    spans.sort_by(|x, y| x.0.total_cmp(&y.0));
    spans
}

/// Issue 12, edges that fade: a facade side 700 px long, slanted 6 degrees, against a sky whose level
/// rises along it from darker than the facade to brighter, so the edge's contrast fades to zero and
/// changes sign halfway. It is one line (the follower's hysteresis carries it where the contrast is
/// weak and the polarity-flip gap rule bridges the crossing), in both vote spaces and on both
/// backends; before, it came out as two pieces with a 60-row hole.
#[test]
fn an_edge_whose_contrast_fades_and_changes_sign_is_one_line() {
    use nalgebra::Vector2;
    const EDGE_PX: f64 = 700.0;
    const COVERAGE: f64 = 0.95;
    let cam = Camera::new(640, 800, 900.0, 900.0, 320.0, 400.0, Distortion::None).expect("camera");
    let s = 6.0f64.to_radians();
    let dir = Vector2::new(s.sin(), s.cos());
    let top = Vector2::new(260.3, 50.4);
    let normal = Vector2::new(dir.y, -dir.x);
    // The facade (level 120) left of the edge; the sky right of it, from 185 at the top to 55 at
    // the bottom of the edge.
    let facade = move |p: Vector2<f64>| (p - top).dot(&normal) <= 0.0;
    let sky = move |p: Vector2<f64>| {
        let t = ((p - top).dot(&dir) / EDGE_PX).clamp(0.0, 1.0);
        185.0 - 130.0 * t
    };
    let mut img = paint(cam.width, cam.height, &sky, &[(120.0, &facade)]);
    // Mild noise (deterministic), as a camera's.
    let mut rng = Rng::new(12);
    for v in img.data.iter_mut() {
        *v = (*v as f64 + rng.range(-2.0, 2.0)).round().clamp(0.0, 255.0) as u8;
    }
    // Only the edge's own extent counts: crop the frame to the rows it spans.
    let (y0, y1) = (top.y, top.y + EDGE_PX * dir.y);
    let mut backends = vec![BackendChoice::Cpu];
    if gpu().is_some() {
        backends.push(BackendChoice::Gpu);
    }
    for backend in backends {
        let mut det = Detector::new(cam, DetectOptions::default(), backend).expect("detector");
        for predicted in [None, Some(Vector3::new(dir.x, dir.y, 0.0))] {
            let d = det.detect(&img, predicted).expect("detect");
            let spans: Vec<(f64, f64)> = spans_along(&d, top, dir, 1.0)
                .into_iter()
                .filter(|(lo, hi)| hi > lo && *lo < (y1 - y0) / dir.y)
                .collect();
            assert_eq!(
                spans.len(),
                1,
                "{backend:?} predicted {}: the edge came out as {spans:?}",
                predicted.is_some()
            );
            let (lo, hi) = spans[0];
            assert!(
                hi - lo >= COVERAGE * EDGE_PX,
                "{backend:?}: one line but {lo:.0}..{hi:.0} of 0..{EDGE_PX}"
            );
        }
    }
}

/// Issue 12, every segment on a line: a column of four windows whose right edges run 2.5 px inside a
/// facade's side (a long parallel edge). Each window edge is its own segment (the follower does not
/// bridge the 12, 20 and 40 px gaps through the facade side beside them, and the side's peak does
/// not hide the column's), and the facade side is found whole.
#[test]
fn collinear_window_edges_beside_a_facade_side_are_each_reported() {
    use nalgebra::Vector2;
    const WINDOW_PX: f64 = 120.0;
    let cam = Camera::new(640, 900, 900.0, 900.0, 320.0, 450.0, Distortion::None).expect("camera");
    let s = 4.0f64.to_radians();
    let dir = Vector2::new(s.sin(), s.cos());
    let normal = Vector2::new(dir.y, -dir.x);
    let side_top = Vector2::new(330.4, 40.2);
    let edge_top = side_top - normal * 2.5;
    // Window k spans [start, start + WINDOW_PX] along the column; gaps 12, 20 and 40 px.
    let starts = [10.0, 142.0, 282.0, 442.0];
    let facade = move |p: Vector2<f64>| {
        let (a, u) = ((p - side_top).dot(&dir), (p - side_top).dot(&normal));
        (-5.0..=800.0).contains(&a) && (-250.0..=0.0).contains(&u)
    };
    let window = move |p: Vector2<f64>| {
        let (a, u) = ((p - edge_top).dot(&dir), (p - edge_top).dot(&normal));
        (-60.0..=0.0).contains(&u) && starts.iter().any(|s| (*s..=s + WINDOW_PX).contains(&a))
    };
    let img = paint(
        cam.width,
        cam.height,
        &|_| 40.0,
        &[(150.0, &facade), (70.0, &window)],
    );
    let mut backends = vec![BackendChoice::Cpu];
    if gpu().is_some() {
        backends.push(BackendChoice::Gpu);
    }
    for backend in backends {
        let mut det = Detector::new(cam, DetectOptions::default(), backend).expect("detector");
        for predicted in [None, Some(Vector3::new(dir.x, dir.y, 0.0))] {
            let d = det.detect(&img, predicted).expect("detect");
            let windows = spans_along(&d, edge_top, dir, 0.8);

            let want = [
                (starts[0], starts[0] + WINDOW_PX),
                (starts[1], starts[1] + WINDOW_PX),
                (starts[2], starts[2] + WINDOW_PX),
                (starts[3], starts[3] + WINDOW_PX),
            ];
            let ends_ok = windows.len() == want.len()
                && windows
                    .iter()
                    .zip(&want)
                    .all(|(g, w)| (g.0 - w.0).abs() <= 4.0 && (g.1 - w.1).abs() <= 4.0);
            assert!(
                ends_ok,
                "{backend:?} predicted {}: window edges {windows:?}, want {want:?}",
                predicted.is_some()
            );
            let side = spans_along(&d, side_top, dir, 0.8);
            assert!(
                side.len() == 1 && side[0].1 - side[0].0 >= 790.0,
                "{backend:?}: facade side {side:?}"
            );
        }
    }
}

/// Issue 12, precision on real photos: the consensus bounds a segment's angle to the vanishing
/// point's direction as well as its endpoint distance. A 30 px segment 2.5 degrees off the
/// direction to the point has its endpoints 0.65 px from it, inside the 1 px distance, but is
/// refused by the 1 degree angle; a 300 px segment at 0.15 degrees (endpoints 0.4 px off) agrees.
#[test]
fn the_consensus_bounds_short_segments_by_angle() {
    use nalgebra::{Vector2, Vector3};
    use plumbline::detect::consensus::vanishing_consensus;
    use plumbline::detect::segments::{fit_line, Segment};
    let segment = |mid: Vector2<f64>, len: f64, tilt_deg: f64| {
        let t = tilt_deg.to_radians();
        let dir = Vector2::new(t.sin(), t.cos());
        let (a, b) = (mid - dir * (0.5 * len), mid + dir * (0.5 * len));
        Segment {
            a,
            b,
            line: fit_line(&[a, b]).expect("line"),
            points: len as usize,
            rms_px: 0.1,
        }
    };
    // The vertical vanishing point at infinity: plumb segments are vertical.
    let vp = Vector3::new(0.0, 1.0, 0.0);
    let segs = [
        segment(Vector2::new(100.0, 300.0), 400.0, 0.0),
        segment(Vector2::new(300.0, 300.0), 400.0, 0.0),
        segment(Vector2::new(500.0, 200.0), 30.0, 2.5),
        segment(Vector2::new(700.0, 300.0), 300.0, 0.15),
    ];
    let o = DetectOptions::default();
    let (_, plumb) = vanishing_consensus(&segs, &o.agreement(), Some(vp));
    assert_eq!(plumb, vec![true, true, false, true]);
    // By distance alone (a 3 degree angle bound) the short one would pass.
    let loose = DetectOptions {
        consensus_deg: 3.0,
        ..o
    };
    let (_, plumb) = vanishing_consensus(&segs, &loose.agreement(), Some(vp));
    assert_eq!(plumb, vec![true, true, true, true]);
}

/// 16-bit frames whose samples fill only 10 or 12 bits (a machine-vision sensor's Mono10/Mono12
/// written unshifted) are seen at their full contrast: the real photo `assets/photos/building.jpg`
/// in gray gives the same lines, to the last bit, as 8-bit, as full-range 16-bit (`v * 257`) and
/// as 12- and 10-bit samples in a 16-bit frame (`v << 4`, `v << 2`), on every backend. (Keeping
/// the top byte, the 12-bit frame lost half its lines and the 10-bit one all of them.)
#[test]
fn sixteen_bit_frames_of_10_or_12_significant_bits_give_the_8_bit_lines() {
    let photo = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/photos/building.jpg");
    let rgb = plumbline::image::read_image(&photo).expect("photo");
    let gray = plumbline::detect::to_gray8(&rgb);
    let (w, h) = (gray.width, gray.height);
    let cam = Camera::new(
        w,
        h,
        0.9 * w as f64,
        0.9 * w as f64,
        (w as f64 - 1.0) / 2.0,
        (h as f64 - 1.0) / 2.0,
        Distortion::None,
    )
    .expect("camera");
    let wide = |f: &dyn Fn(u16) -> u16| {
        let mut img = Image::new(w, h, PixelFormat::Gray16);
        for (o, &v) in img.data.chunks_exact_mut(2).zip(&gray.data) {
            o.copy_from_slice(&f(v as u16).to_le_bytes());
        }
        img
    };
    let frames = [
        ("full", wide(&|v| v * 257)),
        ("12-bit", wide(&|v| v << 4)),
        ("10-bit", wide(&|v| v << 2)),
    ];
    for backend in [BackendChoice::Cpu, BackendChoice::Gpu] {
        let Ok(mut det) = Detector::new(cam, DetectOptions::default(), backend) else {
            assert!(
                std::env::var_os("PLUMBLINE_REQUIRE_GPU").is_none(),
                "no GPU adapter"
            );
            continue;
        };
        let reference = det.detect(&gray, None).expect("8-bit").plumb_lines();
        assert!(
            reference.len() >= 20,
            "{backend:?}: {} lines",
            reference.len()
        );
        for (name, frame) in &frames {
            let lines = det.detect(frame, None).expect("16-bit").plumb_lines();
            assert_eq!(lines, reference, "{backend:?}: {name}");
        }
    }
}

/// A rough mounting (`calibrate --initial`) may be this far off about the optical axis in
/// [`a_rolled_camera_finds_its_plumb_lines_about_its_vanishing_points`], degrees.
const ROUGH_MOUNT_ERROR_DEG: f64 = 8.0;
/// A first-round calibration from the lines found about a rough mounting lands this close to the
/// truth, degrees (measured 0.03-0.1 on these views; the second round refines it further).
const FIRST_ROUND_ERROR_DEG: f64 = 0.5;

/// A camera mounted rolled about its optical axis by 30°, 60° and 90° (portrait): its plumb lines
/// lie that far off the image vertical, outside the default 20° band, and neither round found them.
/// With a calibration's predicted vanishing points the band widens to them (to 45°; beyond, the
/// transposed frame is searched, where the lines lie within 45° of the vertical), and the lines are
/// found as well as on an unrolled camera; about a rough mounting (8° off) the first round's free
/// search widens likewise, and the calibration from its lines lands on the truth.
#[test]
fn a_rolled_camera_finds_its_plumb_lines_about_its_vanishing_points() {
    let cam = camera();
    let options = DetectOptions::default();
    let mut det = Detector::new(cam, options.clone(), BackendChoice::Cpu).expect("detector");
    for roll in [30.0f64, 60.0, 90.0] {
        let rolled = mount() * rot_z(roll.to_radians());
        let rough = rolled * rot_z(ROUGH_MOUNT_ERROR_DEG.to_radians());
        let (mut wanted, mut found, mut detected, mut matched) = (0, 0, 0, 0);
        let mut views = Vec::new();
        for i in 0..VIEWS {
            let scene = FacadeScene::street(1000 + i as u64);
            let reading = synth::system1_readings()[i % 12];
            let img = scene
                .render(&cam, &rolled, &reading, PixelFormat::Gray8, i as u64)
                .expect("render");
            let truth = scene
                .plumb_lines(&cam, &rolled, &reading, 1.0)
                .expect("truth");
            let vp = predicted_vanishing_point(&cam, &rolled, &reading).expect("vp");
            let d = det.detect(&img, Some(vp)).expect("detect");
            let s = score_detection(&cam, &d.plumb_lines(), &truth, options.min_length_px);
            wanted += s.counts[0];
            found += s.counts[1];
            detected += s.counts[2];
            matched += s.counts[3];
            let about = predicted_vanishing_point(&cam, &rough, &reading).expect("vp");
            views.push(ImageObservation {
                name: format!("rolled{i}"),
                reading,
                lines: det
                    .detect_roughly(&img, about)
                    .expect("detect")
                    .plumb_lines(),
            });
        }
        let (recall, precision) = (
            found as f64 / wanted as f64,
            matched as f64 / detected as f64,
        );
        eprintln!("rolled {roll}°: recall {recall:.3}, precision {precision:.3}");
        assert!(
            wanted > 100,
            "{roll}°: too few true lines ({wanted}) for a statistic"
        );
        assert!(recall >= MIN_RECALL, "{roll}°: recall {recall}");
        assert!(precision >= MIN_PRECISION, "{roll}°: precision {precision}");
        let cal = calibrate(&cam, &views, &SolverOptions::default()).expect("first round");
        let error = rotation_angle_between(&cal.r_ic, &rolled).to_degrees();
        eprintln!("{roll}°: first round about the rough mounting {error:.3}° from the truth");
        assert!(error <= FIRST_ROUND_ERROR_DEG, "{roll}°: {error}°");
    }
}

/// How close `calibrate --images` without a starting mounting lands on a rolled camera's mounting,
/// degrees (measured 0.001-0.008 on these views).
const ROLLED_IMAGES_ERROR_DEG: f64 = 0.05;

/// A camera mounted rolled about its optical axis, calibrated from image files with no starting
/// mounting: the first round's band about the image vertical finds no lines at 45°, and at 70° and
/// 120° a few lines or a building's horizontals, which calibrated to a mounting 91° and 163° off
/// the truth without a word. The searches 30° and 60° off the vertical find the plumb lines, and
/// the calibration lands on the truth; an upright camera keeps the band about the vertical. At -45°
/// and 135° a rolled search holds the plumb lines on one side of the vertical and the horizontals,
/// as many, on the other: together they were degenerate (two mountings a half-turn apart), and the
/// side holding the plumb lines alone calibrates.
#[test]
fn a_rolled_camera_is_calibrated_from_images_without_a_starting_mounting() {
    use plumbline::detect::files::calibrate_from_images;
    let dir = crate::util::TempDir::new("rolled-images");
    let cam = camera();
    let mut det =
        Detector::new(cam, DetectOptions::default(), BackendChoice::Cpu).expect("detector");
    for (roll, searched) in [
        (0.0f64, None),
        (45.0, Some(30.0)),
        (-45.0, Some(30.0)),
        (70.0, Some(60.0)),
        (120.0, Some(60.0)),
        (135.0, Some(60.0)),
    ] {
        let rolled = synth::system1_r_ic() * rot_z(roll.to_radians());
        let (mut files, mut readings) = (Vec::new(), Vec::new());
        for i in 0..VIEWS {
            let reading = synth::system1_readings()[i % 12];
            let img = FacadeScene::street(2000 + i as u64)
                .render(&cam, &rolled, &reading, PixelFormat::Gray8, i as u64)
                .expect("render");
            let path = dir.join(&format!("roll{roll}_{i}.png"));
            plumbline::image::write_image(&img, &path).expect("write");
            files.push(path);
            readings.push(reading);
        }
        let result = calibrate_from_images(
            &mut det,
            &files,
            &readings,
            &SolverOptions::default(),
            |_, _, _| {},
        )
        .expect("calibrated");
        let error = rotation_angle_between(&result.calibration.r_ic, &rolled).to_degrees();
        eprintln!(
            "rolled {roll}°: first round searched {:?}, {error:.4}° from the truth",
            result.first_round_rolled_deg
        );
        assert_eq!(result.first_round_rolled_deg, searched, "{roll}°");
        assert!(error <= ROLLED_IMAGES_ERROR_DEG, "{roll}°: {error}°");
    }
}

/// An upright camera whose lines are too few and short to fix the mounting is refused, not
/// calibrated from half of a rolled search's lines: the demo's twelve views at half size (512 x
/// 384) give the band about the vertical 93 lines that two mountings a half-turn apart explain
/// equally well, and a rolled search finds the same 93, one side of which had calibrated to a
/// mounting 42° off the truth (residual 0.18 px, exit 0).
#[test]
fn an_upright_camera_with_too_few_lines_is_refused_not_calibrated_from_a_rolled_search() {
    use image::imageops::{resize, FilterType};
    use plumbline::detect::files::calibrate_from_images;
    let dir = crate::util::TempDir::new("half-demo");
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scene");
    let full = plumbline::io::read_camera(&assets.join("camera.json")).expect("camera");
    let half = Camera::new(
        full.width / 2,
        full.height / 2,
        full.fx / 2.0,
        full.fy / 2.0,
        (full.cx + 0.5) / 2.0 - 0.5,
        (full.cy + 0.5) / 2.0 - 0.5,
        full.distortion,
    )
    .expect("half camera");
    let (mut files, mut readings) = (Vec::new(), Vec::new());
    for (i, reading) in synth::system1_readings().iter().enumerate() {
        let name = format!("view{:02}.jpg", i + 1);
        let view = image::open(assets.join(&name)).expect("view").to_luma8();
        let small = resize(&view, half.width, half.height, FilterType::Lanczos3);
        let path = dir.join(&name.replace(".jpg", ".png"));
        small.save(&path).expect("write");
        files.push(path);
        readings.push(*reading);
    }
    let mut det =
        Detector::new(half, DetectOptions::default(), BackendChoice::Cpu).expect("detector");
    let e = calibrate_from_images(
        &mut det,
        &files,
        &readings,
        &SolverOptions::default(),
        |_, _, _| {},
    )
    .expect_err("too few lines to fix the mounting")
    .to_string();
    assert!(e.contains("explain the lines equally well"), "{e}");
    assert!(e.contains("too few or too short"), "{e}");
    // The command line says which setting may help, and with it the mounting is found: the
    // default for frames of this size (30 px), or the flag.
    let cam = dir.join("camera.json");
    plumbline::io::write_camera(&cam, &half).expect("camera file");
    let csv = std::fs::read_to_string(assets.join("readings.csv")).expect("readings");
    let rows: Vec<&str> = csv.lines().filter(|l| !l.starts_with("heldout")).collect();
    let readings = dir.write("readings.csv", &rows.join("\n").replace(".jpg", ".png"));
    let out = dir.join("calib.json");
    let run = || crate::util::Cmd::on_images(dir.path(), "calibrate", &cam, &files, &readings);
    run()
        .flag("--output", &out)
        .flag("--min-length", "60")
        .fails(&["too few or too short", "(--min-length 30)"]);
    assert!(!out.exists());
    for flag in [None, Some("30")] {
        let mut cmd = run();
        if let Some(v) = flag {
            cmd = cmd.flag("--min-length", v);
        }
        cmd.flag("--output", &out).ok();
        let found = plumbline::io::read_calibration(&out)
            .expect("calibration")
            .r_ic;
        let error = rotation_angle_between(&found, &synth::system1_r_ic()).to_degrees();
        assert!(error < HALF_SIZE_ERROR_DEG, "{flag:?}: {error}°");
        std::fs::remove_file(&out).expect("remove");
    }
    // The practical experiments say the same of too short lines (their 8 calibration views keep 31
    // lines at 120 px) and leave no report folder; at the default they run.
    let views = dir.join("views");
    std::fs::create_dir(&views).expect("views");
    for f in &files {
        std::fs::copy(f, views.join(f.file_name().expect("name"))).expect("copy");
    }
    let report = dir.join("report");
    let experiment =
        |cmd: &str| crate::util::Cmd::on_images(dir.path(), cmd, &cam, [&views], &readings);
    for cmd in ["evaluate", "compare"] {
        experiment(cmd)
            .flag("--min-length", "120")
            .flag("--output", &report)
            .fails(&["too few or too short", "(--min-length 60)"]);
        assert!(!report.exists(), "{cmd}");
    }
    experiment("evaluate").flag("--output", &report).ok();
    assert!(report.join("report.md").is_file());
}

/// How close the demo's views at half size calibrate with lines of 30 px (the default at
/// 512 x 384, and the flag), degrees (0.018).
const HALF_SIZE_ERROR_DEG: f64 = 0.1;
