//! Output canvases for a correction: the input's size (default), `Fit` (a canvas holding the whole
//! corrected frame) and `Crop` (the largest axis-aligned rectangle with no empty pixels).
//!
//! A canvas changes `K_out` by a translation (and the output size): `H = T H_12`.

use nalgebra::{Matrix3, Vector2, Vector3};

use super::{WarpMap, MAX_OUTPUT_PIXELS};
use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::image::MAX_IMAGE_SIDE;

/// Sampling step along the input border when bounding the corrected frame, pixels.
const BORDER_STEP: u32 = 4;
/// A fit canvas may hold at most this many times the input's pixels.
pub const MAX_FIT_AREA_RATIO: f64 = 4.0;
/// Cells per side of the coarse validity grid used to find the crop rectangle.
const CROP_GRID: u32 = 256;

/// Which output canvas a correction uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Canvas {
    /// The input's size and `K_out = K`.
    #[default]
    Same,
    /// The smallest canvas holding the whole corrected frame.
    Fit,
    /// The largest rectangle inside the corrected frame with no empty pixels.
    Crop,
}

fn translation(tx: f64, ty: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, tx, 0.0, 1.0, ty, 0.0, 0.0, 1.0)
}

/// Corrected (output) positions of the input frame's border, raw border -> undistort -> `h12`;
/// `canvas` (fit or crop) is the canvas being planned, named in the error.
fn corrected_border(
    camera: &Camera,
    h12: &Matrix3<f64>,
    canvas: Canvas,
) -> Result<Vec<Vector2<f64>>> {
    let (w, h) = (camera.width, camera.height);
    let mut pts = Vec::new();
    let xs: Vec<u32> = (0..w)
        .step_by(BORDER_STEP as usize)
        .chain([w - 1])
        .collect();
    let ys: Vec<u32> = (0..h)
        .step_by(BORDER_STEP as usize)
        .chain([h - 1])
        .collect();
    let mut raw = Vec::new();
    for &x in &xs {
        raw.push((x, 0));
        raw.push((x, h - 1));
    }
    for &y in &ys {
        raw.push((0, y));
        raw.push((w - 1, y));
    }
    for (x, y) in raw {
        let u = camera.undistort_pixel(&Vector2::new(x as f64, y as f64));
        let q = h12 * Vector3::new(u.x, u.y, 1.0);
        if q.z <= 0.0 {
            // The crop canvas is searched inside the fit canvas, so neither can be planned.
            let what = match canvas {
                Canvas::Crop => "the crop canvas cannot be bounded",
                _ => "no finite canvas holds it",
            };
            return Err(Error::Degenerate(format!(
                "the corrected frame reaches the horizon, so {what}; use the same-size canvas"
            )));
        }
        pts.push(Vector2::new(q.x / q.z, q.y / q.z));
    }
    Ok(pts)
}

/// The corrected frame's bounding box on whole pixels, `(x0, y0, w, h)`: its top-left pixel and
/// size. A border within the warp's slack of a whole pixel is on it: the identity's -1e-13 .. 639
/// spans 640 columns, not 641 (a black column each side).
fn bounds(camera: &Camera, h12: &Matrix3<f64>, canvas: Canvas) -> Result<(f64, f64, f64, f64)> {
    let pts = corrected_border(camera, h12, canvas)?;
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in &pts {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    let e = super::SOURCE_SLACK_PX;
    let (x0, y0) = ((x0 + e).floor(), (y0 + e).floor());
    Ok((
        x0,
        y0,
        (x1 - e).ceil() - x0 + 1.0,
        (y1 - e).ceil() - y0 + 1.0,
    ))
}

/// The canvas holding the whole corrected frame: the homography and size. `canvas` is the canvas
/// being planned (fit, or crop, which is searched inside it), named in the errors; neither can be
/// suggested when this fails.
fn fit_canvas(
    camera: &Camera,
    h12: &Matrix3<f64>,
    canvas: Canvas,
) -> Result<(Matrix3<f64>, (u32, u32))> {
    fit_within(camera, h12, canvas, bounds(camera, h12, canvas)?)
}

/// [`fit_canvas`] of the corrected frame's [`bounds`] already found.
fn fit_within(
    camera: &Camera,
    h12: &Matrix3<f64>,
    canvas: Canvas,
    (x0, y0, w, h): (f64, f64, f64, f64),
) -> Result<(Matrix3<f64>, (u32, u32))> {
    let size = (camera.width, camera.height);
    let what = match canvas {
        Canvas::Crop => "the crop canvas (searched inside that frame)",
        _ => "the fit canvas",
    };
    let area_limit = MAX_FIT_AREA_RATIO * size.0 as f64 * size.1 as f64;
    if w * h > area_limit {
        // Undistorted alone (no tilt), does the frame fit? If not, the lens is the cause.
        let (_, _, lw, lh) = bounds(camera, &Matrix3::identity(), canvas)?;
        if lw * lh > area_limit {
            return Err(Error::Degenerate(format!(
                "the corrected frame would span {w:.0}x{h:.0} pixels, more than {MAX_FIT_AREA_RATIO}x \
                 the input's pixels, and the lens alone makes it so (undistorted at no tilt, the frame spans \
                 {lw:.0}x{lh:.0}: a wide lens's corners undistort far out) for {what}; use the \
                 same-size canvas"
            )));
        }
        return Err(Error::Degenerate(format!(
            "the corrected frame would span {w:.0}x{h:.0} pixels, more than {MAX_FIT_AREA_RATIO}x the \
             input's pixels: the tilt is too strong for {what}; use the same-size canvas"
        )));
    }
    if w > f64::from(MAX_IMAGE_SIDE)
        || h > f64::from(MAX_IMAGE_SIDE)
        || w * h > MAX_OUTPUT_PIXELS as f64
    {
        return Err(Error::Degenerate(format!(
            "the corrected frame would span {w:.0}x{h:.0} pixels, over the largest output \
             ({MAX_IMAGE_SIDE} a side, {MAX_OUTPUT_PIXELS} pixels): the tilt is too strong for {what}; \
             use the same-size canvas"
        )));
    }
    Ok((translation(-x0, -y0) * h12, (w as u32, h as u32)))
}

/// The homography (undistorted input -> output pixel) and output size for `canvas`. A canvas that
/// cannot be planned says so and suggests another canvas that may work, never itself.
pub fn plan_canvas(
    camera: &Camera,
    h12: &Matrix3<f64>,
    canvas: Canvas,
) -> Result<(Matrix3<f64>, (u32, u32))> {
    let size = (camera.width, camera.height);
    match canvas {
        Canvas::Same => {
            if u64::from(size.0) * u64::from(size.1) > MAX_OUTPUT_PIXELS {
                return Err(Error::invalid(
                    "camera",
                    format!(
                        "its {}x{} frames are over the largest output of {MAX_OUTPUT_PIXELS} pixels",
                        size.0, size.1
                    ),
                ));
            }
            Ok((*h12, size))
        }
        Canvas::Fit => fit_canvas(camera, h12, Canvas::Fit),
        Canvas::Crop => {
            let (fit_h, (fw, fh)) = crop_search_canvas(camera, h12)?;
            let map = WarpMap::correction(camera, &fit_h, (fw, fh))?;
            let rect = largest_valid_rectangle(&map).ok_or_else(|| {
                Error::Degenerate(
                    "no part of the corrected frame is free of empty pixels, so the crop canvas is \
                     empty; use the same-size or the fit canvas"
                        .into(),
                )
            })?;
            let (rx, ry, rw, rh) = rect;
            Ok((translation(-(rx as f64), -(ry as f64)) * fit_h, (rw, rh)))
        }
    }
}

/// The canvas the crop rectangle is searched in: the fit canvas, or where that is over
/// [`MAX_FIT_AREA_RATIO`] times the input (a wide lens, whose corners undistort far out), the part
/// of it twice the input's width and height about the corrected frame's centre, which holds the
/// region without empty pixels of any lens plumbline accepts (a rectangle found there has sources
/// throughout whatever it misses).
fn crop_search_canvas(camera: &Camera, h12: &Matrix3<f64>) -> Result<(Matrix3<f64>, (u32, u32))> {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let found = bounds(camera, h12, Canvas::Crop)?;
    let (x0, y0, bw, bh) = found;
    if bw * bh <= MAX_FIT_AREA_RATIO * w * h {
        return fit_within(camera, h12, Canvas::Crop, found);
    }
    let centre = camera.undistort_pixel(&super::frame_centre((camera.width, camera.height)));
    let q = h12 * Vector3::new(centre.x, centre.y, 1.0);
    if q.z <= 0.0 {
        return fit_within(camera, h12, Canvas::Crop, found);
    }
    let (cx, cy) = ((q.x / q.z).round(), (q.y / q.z).round());
    let left = (cx - w).max(x0);
    let top = (cy - h).max(y0);
    let right = (cx + w).min(x0 + bw - 1.0);
    let bottom = (cy + h).min(y0 + bh - 1.0);
    if right < left || bottom < top {
        return fit_within(camera, h12, Canvas::Crop, found);
    }
    let size = ((right - left + 1.0) as u32, (bottom - top + 1.0) as u32);
    Ok((translation(-left, -top) * h12, size))
}

/// Largest axis-aligned rectangle `(x, y, w, h)` of output pixels all of which have a source.
fn largest_valid_rectangle(map: &WarpMap) -> Option<(u32, u32, u32, u32)> {
    let (w, h) = map.out_size;
    let step = (w.max(h) / CROP_GRID).max(1);
    let gw = w.div_ceil(step) as usize;
    let gh = h.div_ceil(step) as usize;
    let valid = |gx: usize, gy: usize| {
        let x = (gx as u32 * step).min(w - 1) as f64;
        let y = (gy as u32 * step).min(h - 1) as f64;
        map.source(x, y).is_some()
    };
    // Largest all-valid rectangle of grid samples (histogram method).
    let mut heights = vec![0usize; gw];
    let mut best = (0usize, 0usize, 0usize, 0usize, 0usize); // area, gx0, gy0, gx1, gy1 (inclusive)
    for gy in 0..gh {
        for (gx, hgt) in heights.iter_mut().enumerate() {
            *hgt = if valid(gx, gy) { *hgt + 1 } else { 0 };
        }
        let mut stack: Vec<usize> = Vec::new();
        for i in 0..=gw {
            let cur = if i < gw { heights[i] } else { 0 };
            while let Some(&top) = stack.last() {
                if heights[top] <= cur {
                    break;
                }
                stack.pop();
                let height = heights[top];
                let left = stack.last().map(|&l| l + 1).unwrap_or(0);
                let area = height * (i - left);
                if area > best.0 {
                    best = (area, left, gy + 1 - height, i - 1, gy);
                }
            }
            stack.push(i);
        }
    }
    if best.0 == 0 {
        return None;
    }
    // Pixel rectangle between the samples, then shrink until its whole border has sources (the
    // valid region is simply connected, so then its inside has too).
    let (_, gx0, gy0, gx1, gy1) = best;
    let mut x0 = gx0 as u32 * step;
    let mut y0 = gy0 as u32 * step;
    let mut x1 = (gx1 as u32 * step).min(w - 1);
    let mut y1 = (gy1 as u32 * step).min(h - 1);
    loop {
        if x1 < x0 || y1 < y0 {
            return None;
        }
        let top = (x0..=x1).all(|x| map.source(x as f64, y0 as f64).is_some());
        let bottom = (x0..=x1).all(|x| map.source(x as f64, y1 as f64).is_some());
        let left = (y0..=y1).all(|y| map.source(x0 as f64, y as f64).is_some());
        let right = (y0..=y1).all(|y| map.source(x1 as f64, y as f64).is_some());
        if top && bottom && left && right {
            return Some(grown(map, (x0, y0, x1, y1), step));
        }
        if !top {
            y0 += 1;
        }
        if !bottom {
            y1 = y1.saturating_sub(1);
        }
        if !left {
            x0 += 1;
        }
        if !right {
            x1 = x1.saturating_sub(1);
        }
    }
}

/// The valid rectangle `(x0, y0, x1, y1)` (inclusive) of `map` grown by up to `step - 1` pixels a
/// side while each new row or column has sources throughout, as `(x, y, w, h)`: the grid samples
/// every `step` pixels, so an edge of the valid region between two samples (the last column of an
/// identity's 640, at a step of 2) is found here.
fn grown(map: &WarpMap, rect: (u32, u32, u32, u32), step: u32) -> (u32, u32, u32, u32) {
    let (w, h) = map.out_size;
    let (mut x0, mut y0, mut x1, mut y1) = rect;
    let row =
        |y: u32, x0: u32, x1: u32| (x0..=x1).all(|x| map.source(x as f64, y as f64).is_some());
    let column =
        |x: u32, y0: u32, y1: u32| (y0..=y1).all(|y| map.source(x as f64, y as f64).is_some());
    for _ in 1..step.max(2) {
        if y0 > 0 && row(y0 - 1, x0, x1) {
            y0 -= 1;
        }
        if y1 + 1 < h && row(y1 + 1, x0, x1) {
            y1 += 1;
        }
        if x0 > 0 && column(x0 - 1, y0, y1) {
            x0 -= 1;
        }
        if x1 + 1 < w && column(x1 + 1, y0, y1) {
            x1 += 1;
        }
    }
    (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}
