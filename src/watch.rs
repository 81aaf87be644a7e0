//! The mount-drift watch and image-only levelling: the vertical vanishing point of a frame's own plumb
//! lines checked against, or used in place of, the inclinometer's prediction.
//!
//! * **Drift** ([`DriftWatch`]). A frame levelled with `H_12 = K_out R_12 K^-1` (eq. 11) is a pinhole
//!   view (camera `K_out`, no distortion) in which the geodetic up direction is predicted to be the
//!   level camera's `-e_y` (`R_12` maps the reading's up, `R_ic^T R_i^T e_z`, to it: eqs. 7, 10), so
//!   the predicted vertical vanishing point lies at infinity straight down the image, `(0, 1, 0)` in
//!   output pixels. The watch finds the frame's own vertical vanishing point `v` ([`own_vertical`]) and
//!   reports `drift_deg`, the angle between the lines `K_out^-1 v` and `e_y` (sign-free). A correct
//!   reading and mount give about 0; a mount that moved since calibration (or a reading that is off)
//!   by `delta` gives about `delta`. Fewer than [`MIN_AGREEING_LINES`] agreeing plumb lines give no
//!   figure.
//! * **The frame's own vertical** ([`own_vertical`]): the detector's free (rho, theta) mode (lines
//!   within `band_deg` of the image vertical), its consensus vanishing point, then a second detection
//!   in a pencil about that point (the vote space of [`crate::detect::hough::VoteSpace::Pencil`], as
//!   `calibrate --images` does in its second round), whose plumb lines refine it by angular residuals
//!   (the interpretation planes of the lines, `K^-1` coordinates, eq. 1: each plane contains the
//!   vertical direction). A pencil about the
//!   *predicted* point is not used: its gate ([`DetectOptions::gate_deg`], 2.5°) loses most of the lines
//!   of a frame whose roll drifted by 2°, the very frames the watch is for.
//! * **Image-only levelling** ([`level_from_frame`]). The detector in its free (rho, theta) mode on a
//!   raw frame gives its own vertical vanishing point ([`own_vertical`], undistorted pixels); `K^-1 v`,
//!   signed to
//!   point to the image top, is the camera-frame up direction, and
//!   [`crate::geometry::levelling::level_from_up`] levels with it exactly as `level` does from
//!   `R_i R_ic` (one shared core: same heading rule `alpha`, same `K_out`, same canvases). A frame with
//!   fewer than [`MIN_AGREEING_LINES`] agreeing plumb lines is refused.

use nalgebra::{Matrix3, Vector3};

use crate::backend::Backend;
use crate::detect::{to_gray8, DetectOptions, Detection, Detector};
use crate::error::{Error, Result};
use crate::geometry::levelling::{level_from_up, up_from_vanishing_point, Levelling};
use crate::geometry::{Camera, Distortion};
use crate::image::Image;
use crate::warp::canvas::{plan_canvas, Canvas};
use crate::warp::WarpMap;

/// Fewest plumb lines that must agree on the vertical vanishing point for a drift figure or for
/// levelling a frame from its own lines (two lines always meet; four that agree are a consensus).
pub const MIN_AGREEING_LINES: usize = 4;

/// Fewest distinct image lines among the agreeing plumb lines for a vertical (a drift figure or a
/// levelling): the pieces of one pole or one building edge lie on one image line and meet anywhere
/// along it, so they pin no vanishing point; three lines leave the scatter about their point one
/// degree of freedom.
pub const MIN_DISTINCT_LINES: usize = 3;

/// Plumb lines whose interpretation planes are within this many pixels over the focal length,
/// radians, are pieces of one image line for [`MIN_DISTINCT_LINES`] (this far apart at the image
/// centre; the two sides of a pole are further apart).
const DISTINCT_LINE_PX: f64 = 3.0;

/// The angular refinement of a vanishing point is used only where the smallest eigenvalue of its
/// normal matrix is at most this fraction of the next (the lines pin one direction down).
const MAX_REFINE_EIGEN_RATIO: f64 = 0.1;

/// Largest skew or bottom-row entry of an output camera matrix `K_out` relative to its focal length:
/// a canvas only translates `K`, so anything more is not a levelling's output.
const MAX_K_OUT_SKEW: f64 = 1e-9;

/// The angle, radians, between the lines along `a` and `b` (sign-free: 0 to 90°).
fn line_angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b).abs())
}

/// The camera of a levelled frame: `K_out` of the canvas (a translation of the input's `K`, or the
/// `k_out` the levelling used, which `H = T H_12` shifts), no distortion, the canvas's size; and the
/// canvas's homography (undistorted input pixel -> output pixel) and size, exactly as
/// [`crate::correct::Corrector`] plans them ([`plan_canvas`]). `levelling` must use the input's `K`
/// as `K_out` (as [`crate::geometry::level`] with `k_out = None` does, and the corrector).
pub fn levelled_camera(
    camera: &Camera,
    levelling: &Levelling,
    canvas: Canvas,
) -> Result<(Camera, Matrix3<f64>, (u32, u32))> {
    let (h, size) = plan_canvas(camera, &levelling.h12, canvas)?;
    // H = T K R_12 K^-1, so K_out = T K = H K R_12^T.
    let k_out = h * camera.k() * levelling.r12.transpose();
    let k_out = k_out / k_out[(2, 2)];
    let f = k_out[(0, 0)].abs().max(k_out[(1, 1)].abs());
    let off = [k_out[(0, 1)], k_out[(1, 0)], k_out[(2, 0)], k_out[(2, 1)]];
    if !f.is_finite()
        || off
            .iter()
            .any(|x| !x.is_finite() || x.abs() > MAX_K_OUT_SKEW * f)
    {
        return Err(Error::invalid(
            "levelling",
            "its output camera is not a translation of the input camera's K (a K_out with skew?)",
        ));
    }
    let out = Camera::new(
        size.0,
        size.1,
        k_out[(0, 0)],
        k_out[(1, 1)],
        k_out[(0, 2)],
        k_out[(1, 2)],
        Distortion::None,
    )?;
    Ok((out, h, size))
}

/// What the drift watch saw in one levelled frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DriftMeasurement {
    /// The angle between the predicted vertical and the frame's own, degrees; `None` where fewer than
    /// [`MIN_AGREEING_LINES`] plumb lines agree.
    pub drift_deg: Option<f64>,
    /// The standard deviation of `drift_deg`, degrees, from the scatter of the lines about the
    /// vertical they give (to first order, over their information along the direction that turns
    /// the vertical away from the image's); `None` with `drift_deg`, and where the lines leave
    /// the vertical undetermined (all parallel in the image: then `drift_deg` is the consensus's).
    pub sigma_deg: Option<f64>,
    /// Plumb lines that agree on the frame's vertical vanishing point.
    pub plumb_lines: usize,
    /// The frame's own up direction in the level camera's frame (unit, y < 0), where measured.
    pub up: Option<Vector3<f64>>,
    /// The detection the figure comes from (output pixels; the second pencil's where one ran).
    pub detection: Detection,
}

/// The mount-drift watch of a stream of levelled frames: one [`Detector`] for the output camera,
/// built once and reused frame after frame.
pub struct DriftWatch {
    detector: Detector,
    backend: Backend,
}

impl DriftWatch {
    /// A watch for frames levelled onto `output` (a pinhole camera, [`Distortion::None`]: its `K` is
    /// the canvas's `K_out` and its size the output size; see [`levelled_camera`]), detecting with
    /// `options` on `backend`.
    pub fn new(output: Camera, options: DetectOptions, backend: &Backend) -> Result<Self> {
        if output.distortion != Distortion::None {
            return Err(Error::invalid(
                "output camera",
                "a levelled frame is a pinhole view: its camera must have no distortion",
            ));
        }
        Ok(DriftWatch {
            detector: Detector::on(output, options, backend)?,
            backend: backend.clone(),
        })
    }

    /// The output camera the watch measures frames of.
    pub fn output(&self) -> &Camera {
        self.detector.camera()
    }

    /// Switches to another output camera (a fit or crop canvas changes with the reading); the
    /// detector is rebuilt only when the camera differs.
    pub fn set_output(&mut self, output: Camera) -> Result<()> {
        if output != *self.detector.camera() {
            let options = self.detector.options().clone();
            *self = DriftWatch::new(output, options, &self.backend)?;
        }
        Ok(())
    }

    /// The drift of one levelled frame, degrees (see [`DriftWatch::measure_detailed`]).
    pub fn measure(&mut self, levelled: &Image) -> Result<Option<f64>> {
        Ok(self.measure_detailed(levelled)?.drift_deg)
    }

    /// [`DriftWatch::measure_detailed`] of a frame levelled through `map`: its pixels without a
    /// source (the empty canvas about a levelled frame) are first filled from their row's nearest
    /// pixel with one ([`fill_empty_canvas`]). The border of the empty canvas leans with the
    /// levelling and is a long straight edge: in a frame with few plumb lines its consensus would
    /// follow it (7-9° of false drift on frames levelled with their true readings).
    pub fn measure_levelled(
        &mut self,
        levelled: &Image,
        map: &WarpMap,
    ) -> Result<DriftMeasurement> {
        let mut gray = to_gray8(levelled);
        fill_empty_canvas(&mut gray, map);
        self.measure_detailed(&gray)
    }

    /// Finds the frame's own vertical in `levelled` (a frame of [`DriftWatch::output`];
    /// [`own_vertical`]) and measures the angle between it and the predicted vertical.
    pub fn measure_detailed(&mut self, levelled: &Image) -> Result<DriftMeasurement> {
        let own = own_vertical(&mut self.detector, levelled)?;
        let camera = *self.detector.camera();
        let up = match own.vanishing_point {
            Some(v) => {
                let d = self.detector.camera().k_inv() * v;
                (d.iter().all(|x| x.is_finite()) && d.norm() > 0.0).then(|| {
                    let up = d.normalize();
                    if up.y > 0.0 {
                        -up
                    } else {
                        up
                    }
                })
            }
            None => None,
        };
        Ok(DriftMeasurement {
            drift_deg: up.map(|u| line_angle(&u, &Vector3::y()).to_degrees()),
            sigma_deg: up.and_then(|u| drift_sigma_deg(&camera, &own.detection, &u)),
            plumb_lines: own.plumb_lines,
            up,
            detection: own.detection,
        })
    }
}

/// A frame's own vertical vanishing point ([`own_vertical`]).
#[derive(Debug, Clone, PartialEq)]
pub struct OwnVertical {
    /// The consensus vertical vanishing point (undistorted pixels of the detector's camera,
    /// homogeneous); `None` where fewer than [`MIN_AGREEING_LINES`] plumb lines agree.
    pub vanishing_point: Option<Vector3<f64>>,
    /// Plumb lines that agree on it (of the detection below).
    pub plumb_lines: usize,
    /// The distinct image lines they lie on (pieces of one edge are one: [`MIN_DISTINCT_LINES`]).
    pub distinct_lines: usize,
    /// The detection it comes from: the pencil's, or the free one's where the pencil found fewer than
    /// [`MIN_AGREEING_LINES`] agreeing lines.
    pub detection: Detection,
}

/// The vertical vanishing point of `frame`'s own plumb lines: `detector` (built for the frame's
/// camera) in its free mode, then in a pencil about the free consensus, whose consensus is kept where
/// at least [`MIN_AGREEING_LINES`] lines agree on it (otherwise the free one, where as many agree).
pub fn own_vertical(detector: &mut Detector, frame: &Image) -> Result<OwnVertical> {
    let free = detector.detect(frame, None)?;
    let Some(v) = agreed(&free) else {
        return Ok(OwnVertical {
            vanishing_point: None,
            plumb_lines: free.len_plumb(),
            distinct_lines: distinct_lines(detector.camera(), &free),
            detection: free,
        });
    };
    let pencil = detector.detect(frame, Some(v))?;
    let detection = if agreed(&pencil).is_some() {
        pencil
    } else {
        free
    };
    let camera = *detector.camera();
    let distinct = distinct_lines(&camera, &detection);
    Ok(OwnVertical {
        vanishing_point: agreed(&detection)
            .filter(|_| distinct >= MIN_DISTINCT_LINES)
            .map(|v| refine_vertical(&camera, &detection, v)),
        plumb_lines: detection.len_plumb(),
        distinct_lines: distinct,
        detection,
    })
}

/// The vertical vanishing point refined from `d`'s plumb lines by angular residuals: `u` minimising
/// `sum_i L_i (n_i . u)^2` over unit directions, `n_i` the unit normal of line `i`'s interpretation plane
/// (through the camera centre and its endpoints, `K^-1` coordinates) and `L_i` its length (the inverse of
/// its endpoints' variance); `v = K u`. The detector's consensus minimises algebraic residuals in pixels,
/// which for a far point (a few degrees from infinity, as a drifted levelled frame's) leaves it tens of
/// percent off in distance, i.e. tenths of a degree; the angular form is as well conditioned near
/// infinity as anywhere. `v` (the consensus) is kept where the lines do not determine a direction.
fn refine_vertical(camera: &Camera, d: &Detection, v: Vector3<f64>) -> Vector3<f64> {
    let m = plane_normals(camera, d);
    let eig = m.symmetric_eigen();
    let mut order: Vec<usize> = (0..3).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    // The smallest eigenvalue must be clearly the smallest: lines all through one point.
    let (e0, e1) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
    if !(e1 > 0.0 && e0 <= MAX_REFINE_EIGEN_RATIO * e1) {
        return v;
    }
    let u = eig.eigenvectors.column(order[0]).into_owned();
    let refined = camera.k() * u;
    if refined.iter().all(|x| x.is_finite()) {
        refined
    } else {
        v
    }
}

/// The unit normals `n_i` of `d`'s plumb lines' interpretation planes (through the camera centre and
/// the line's endpoints, `K^-1` coordinates), each with its line's length `L_i` in pixels.
fn plumb_normals(camera: &Camera, d: &Detection) -> Vec<(Vector3<f64>, f64)> {
    let k_inv = camera.k_inv();
    let ray = |p: &nalgebra::Vector2<f64>| k_inv * Vector3::new(p.x, p.y, 1.0);
    d.lines
        .iter()
        .filter(|l| l.plumb)
        .filter_map(|l| {
            let n = ray(&l.segment.a).cross(&ray(&l.segment.b));
            (n.norm() > 0.0).then(|| (n.normalize(), l.segment.length()))
        })
        .collect()
}

/// The normal matrix `sum_i L_i n_i n_i^T` of `d`'s plumb lines ([`plumb_normals`]).
fn plane_normals(camera: &Camera, d: &Detection) -> Matrix3<f64> {
    plumb_normals(camera, d)
        .iter()
        .fold(Matrix3::zeros(), |m, (n, length)| {
            m + n * n.transpose() * *length
        })
}

/// The distinct image lines `d`'s plumb lines lie on: their interpretation planes' normals
/// ([`plumb_normals`]), greedily grouped within [`DISTINCT_LINE_PX`] over the focal length
/// (sign-free).
fn distinct_lines(camera: &Camera, d: &Detection) -> usize {
    let cos_same = (DISTINCT_LINE_PX / camera.fx.max(camera.fy)).cos();
    let mut groups: Vec<Vector3<f64>> = Vec::new();
    for (n, _) in plumb_normals(camera, d) {
        if groups.iter().all(|g| g.dot(&n).abs() < cos_same) {
            groups.push(n);
        }
    }
    groups.len()
}

/// The standard deviation, degrees, of the angle between the vertical `u` (unit) that `d`'s plumb
/// lines give and the image vertical `e_y`, to first order: the lines' weighted scatter about `u`,
/// `s^2 = sum_i L_i (n_i . u)^2 / (N - 2)` with `N` the distinct lines, over the information `g^T M g` along the tangent
/// direction `g` that turns `u` away from `e_y` (`M` of [`plane_normals`]). Near-parallel lines pin
/// the vertical's direction across them and hardly its tilt along them (a near-level frame's pitch):
/// that is where the figure is large. `None` for fewer than [`MIN_DISTINCT_LINES`] or a degenerate
/// `M`.
fn drift_sigma_deg(camera: &Camera, d: &Detection, u: &Vector3<f64>) -> Option<f64> {
    let m = plane_normals(camera, d);
    let lines = distinct_lines(camera, d);
    if lines < MIN_DISTINCT_LINES {
        return None;
    }
    let scatter = (u.transpose() * m * u)[(0, 0)].max(0.0) / (lines - 2) as f64;
    let y = Vector3::y();
    // The tangent direction away from e_y; at u = e_y (no drift) any tangent direction, the worse.
    let away = y - u * u.dot(&y);
    let along = |g: Vector3<f64>| (g.transpose() * m * g)[(0, 0)];
    let information = if away.norm() > 1e-12 {
        along(away.normalize())
    } else {
        let x = Vector3::x();
        let z = Vector3::z();
        along((x - u * u.dot(&x)).normalize()).min(along((z - u * u.dot(&z)).normalize()))
    };
    (information > 0.0)
        .then(|| (scatter / information).sqrt().to_degrees())
        .filter(|s| s.is_finite())
}

/// Rows' columns sampled for a pixel with a source before the border is searched.
const FILL_ROW_SAMPLES: u32 = 32;

/// Pixels inside the border of a levelled frame's empty canvas that the fill also takes (the
/// bilinear warp blends the border's pixels with the empty fill).
pub const FILL_MARGIN_PX: u32 = 2;

/// Fills the pixels of each row of `gray` (a frame levelled through `map`, 8-bit gray) that lie
/// outside the row's span of pixels with a source, and [`FILL_MARGIN_PX`] inside it, with the
/// span's end pixel: the empty canvas then continues its row, with no edge across the border
/// (which leans with the levelling). Rows with no source are left; a frame of another size than
/// the map's output is left whole.
pub fn fill_empty_canvas(gray: &mut Image, map: &WarpMap) {
    let (w, h) = map.out_size;
    if gray.format != crate::image::PixelFormat::Gray8
        || (gray.width, gray.height) != (w, h)
        || w < 2
    {
        return;
    }
    let stride = w as usize;
    for y in 0..h {
        let has = |x: u32| map.source(f64::from(x), f64::from(y)).is_some();
        let samples: Vec<u32> = (0..FILL_ROW_SAMPLES)
            .map(|i| (u64::from(i) * u64::from(w - 1) / u64::from(FILL_ROW_SAMPLES - 1)) as u32)
            .collect();
        let (Some(i_first), Some(i_last)) = (
            samples.iter().position(|&x| has(x)),
            samples.iter().rposition(|&x| has(x)),
        ) else {
            continue;
        };
        // The span's ends: the first and last columns with a source, searched between the last
        // sample without one and the first with one.
        let edge = |mut inside: u32, mut outside: u32| {
            while inside.abs_diff(outside) > 1 {
                let mid = ((u64::from(inside) + u64::from(outside)) / 2) as u32;
                if has(mid) {
                    inside = mid;
                } else {
                    outside = mid;
                }
            }
            inside
        };
        let x0 = match i_first {
            0 => samples[0],
            i => edge(samples[i], samples[i - 1]),
        };
        let x1 = match samples.get(i_last + 1) {
            None => samples[i_last],
            Some(&out) => edge(samples[i_last], out),
        };
        let row = &mut gray.data[y as usize * stride..(y as usize + 1) * stride];
        let (a, b) = (x0 + FILL_MARGIN_PX, x1.saturating_sub(FILL_MARGIN_PX));
        if a > b {
            continue;
        }
        if x0 > 0 || !has(0) {
            let v = row[a as usize];
            row[..a as usize].fill(v);
        }
        if x1 < w - 1 || !has(w - 1) {
            let v = row[b as usize];
            row[b as usize + 1..].fill(v);
        }
    }
}

/// Counting a detection's plumb lines.
trait PlumbCount {
    fn len_plumb(&self) -> usize;
}

impl PlumbCount for Detection {
    fn len_plumb(&self) -> usize {
        self.lines.iter().filter(|l| l.plumb).count()
    }
}

/// The consensus vanishing point of `d`, where at least
/// [`MIN_AGREEING_LINES`] agree.
fn agreed(d: &Detection) -> Option<Vector3<f64>> {
    d.vanishing_point
        .filter(|_| d.len_plumb() >= MIN_AGREEING_LINES)
}

/// The refusal of a frame whose plumb lines are too few to level it from.
fn too_few_lines(own: &OwnVertical) -> Error {
    let plumb_lines = own.plumb_lines;
    if plumb_lines >= MIN_AGREEING_LINES && own.distinct_lines < MIN_DISTINCT_LINES {
        return Error::Degenerate(format!(
            "the frame's {plumb_lines} plumb lines agreeing on a vertical vanishing point lie on {} \
             distinct image line{} (pieces of one edge), fewer than the {MIN_DISTINCT_LINES} needed \
             to level it without a reading",
            own.distinct_lines,
            if own.distinct_lines == 1 { "" } else { "s" }
        ));
    }
    Error::Degenerate(format!(
        "the frame has {plumb_lines} plumb line{} agreeing on a vertical vanishing point, fewer than \
         the {MIN_AGREEING_LINES} needed to level it without a reading",
        if plumb_lines == 1 { "" } else { "s" }
    ))
}

/// A frame levelled from its own vertical vanishing point ([`level_from_frame`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLevelling {
    /// `alpha`, `R_12` and `H_12`, as [`crate::geometry::level`] gives them for a reading.
    pub levelling: Levelling,
    /// The camera-frame up direction the frame's lines give (unit, pointing to the image top).
    pub up_cam: Vector3<f64>,
    /// The consensus vertical vanishing point (undistorted pixels, homogeneous).
    pub vanishing_point: Vector3<f64>,
    /// Plumb lines that agree on it.
    pub plumb_lines: usize,
}

/// Levels a raw frame without a reading: finds its own vertical vanishing point with `detector`
/// (built for the frame's camera; [`own_vertical`]) and levels with the up direction it gives
/// ([`level_from_up`]; `alpha` as there, measured from the camera's own heading; `k_out = None`
/// uses the camera's `K`). Refused ([`Error::Degenerate`], naming the frame's count of agreeing
/// plumb lines and [`MIN_AGREEING_LINES`]) where too few lines agree.
pub fn level_from_frame(
    detector: &mut Detector,
    frame: &Image,
    alpha: Option<f64>,
    k_out: Option<&Matrix3<f64>>,
) -> Result<FrameLevelling> {
    let own = own_vertical(detector, frame)?;
    let v = own.vanishing_point.ok_or_else(|| too_few_lines(&own))?;
    let plumb_lines = own.plumb_lines;
    let camera = *detector.camera();
    let up_cam = up_from_vanishing_point(&camera, &v)?;
    let levelling = level_from_up(&camera, &up_cam, alpha, k_out)?;
    Ok(FrameLevelling {
        levelling,
        up_cam,
        vanishing_point: v,
        plumb_lines,
    })
}
