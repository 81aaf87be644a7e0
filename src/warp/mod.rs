//! The fused undistortion + homography warp: the per-frame map (generated separately from its
//! application), its CPU twin, and output canvases (`--fit`, `--crop`).
//!
//! A [`WarpMap`] sends an output pixel back through `H^-1` to the undistorted input pixel, then through
//! the inverse division model (closed form) to the raw input pixel. [`warp_cpu_into`] applies it with
//! bilinear sampling, in parallel over rows; the GPU kernel (`shaders/warp.wgsl`, [`gpu`]) does the same
//! per pixel. Sources outside `[0, w-1] x [0, h-1]` give 0.

pub mod gpu;

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::image::{Image, PixelFormat, MAX_IMAGE_SIDE};

/// Condition number above which a homography counts as singular.
pub const MAX_HOMOGRAPHY_CONDITION: f64 = 1e10;
/// Rows per parallel task of the CPU warp.
const CPU_ROWS_PER_TASK: usize = 8;

/// Radial model parameters carried by a map (the input camera's intrinsics and `lambda`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadialModel {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Division parameter.
    pub lambda: f64,
}

/// Output pixel -> raw input pixel, for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WarpMap {
    /// Output pixel -> undistorted input pixel (homogeneous), i.e. `H^-1`.
    pub inverse: Matrix3<f64>,
    /// The division model, when the input is distorted.
    pub radial: Option<RadialModel>,
    /// Input frame size.
    pub src_size: (u32, u32),
    /// Output frame size.
    pub out_size: (u32, u32),
}

fn check_size(what: &str, (w, h): (u32, u32)) -> Result<()> {
    if w == 0 || h == 0 || w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(Error::invalid(
            what,
            format!("size {w}x{h} must be between 1x1 and {MAX_IMAGE_SIDE}x{MAX_IMAGE_SIDE}"),
        ));
    }
    Ok(())
}

/// Inverts a homography, refusing singular or non-finite ones.
pub fn invert_homography(h: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    if h.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("homography", "has a non-finite entry"));
    }
    let sv = h.singular_values();
    let (max, min) = (sv.max(), sv.min());
    if !(min > 0.0) || max / min > MAX_HOMOGRAPHY_CONDITION {
        return Err(Error::invalid(
            "homography",
            format!(
                "is singular (condition number {:.3e})",
                max / min.max(f64::MIN_POSITIVE)
            ),
        ));
    }
    h.try_inverse()
        .ok_or_else(|| Error::invalid("homography", "is singular"))
}

impl WarpMap {
    /// A plain homography warp: `h` maps input pixel -> output pixel (no distortion).
    pub fn homography(
        h: &Matrix3<f64>,
        src_size: (u32, u32),
        out_size: (u32, u32),
    ) -> Result<Self> {
        check_size("input image", src_size)?;
        check_size("output size", out_size)?;
        Ok(WarpMap {
            inverse: invert_homography(h)?,
            radial: None,
            src_size,
            out_size,
        })
    }

    /// A correction: `h12` maps the *undistorted* input pixel -> output pixel; the camera's division
    /// model is undone in the same pass.
    pub fn correction(camera: &Camera, h12: &Matrix3<f64>, out_size: (u32, u32)) -> Result<Self> {
        check_size("output size", out_size)?;
        let radial = match camera.distortion.lambda() {
            0.0 => None,
            lambda => Some(RadialModel {
                fx: camera.fx,
                fy: camera.fy,
                cx: camera.cx,
                cy: camera.cy,
                lambda,
            }),
        };
        Ok(WarpMap {
            inverse: invert_homography(h12)?,
            radial,
            src_size: (camera.width, camera.height),
            out_size,
        })
    }

    /// Undistorted input pixel -> raw input pixel (f64), `None` outside the model's domain.
    pub fn distort(&self, u: Vector2<f64>) -> Option<Vector2<f64>> {
        let Some(m) = self.radial else {
            return Some(u);
        };
        let n = Vector2::new((u.x - m.cx) / m.fx, (u.y - m.cy) / m.fy);
        let disc = 1.0 - 4.0 * m.lambda * n.norm_squared();
        if disc < 0.0 {
            return None;
        }
        let d = n * (2.0 / (1.0 + disc.sqrt()));
        Some(Vector2::new(d.x * m.fx + m.cx, d.y * m.fy + m.cy))
    }

    /// Raw input pixel sampled for output pixel (x, y), in f64 (the reference mapping), or `None` when
    /// it falls outside the input.
    pub fn source(&self, x: f64, y: f64) -> Option<Vector2<f64>> {
        let q = self.inverse * Vector3::new(x, y, 1.0);
        if q.z <= 0.0 {
            return None;
        }
        let s = self.distort(Vector2::new(q.x / q.z, q.y / q.z))?;
        let (w, h) = (self.src_size.0 as f64 - 1.0, self.src_size.1 as f64 - 1.0);
        (s.x >= 0.0 && s.y >= 0.0 && s.x <= w && s.y <= h).then_some(s)
    }
}

/// Warps `src` through `map` on the CPU into a new image (the input's pixel type, the map's size).
pub fn warp_cpu(map: &WarpMap, src: &Image) -> Result<Image> {
    let mut dst = Image::new(0, 0, src.format);
    warp_cpu_into(map, src, &mut dst)?;
    Ok(dst)
}

/// Warps `src` through `map` on the CPU into `dst`, reusing its allocation.
pub fn warp_cpu_into(map: &WarpMap, src: &Image, dst: &mut Image) -> Result<()> {
    if (src.width, src.height) != map.src_size {
        return Err(Error::invalid(
            "input image",
            format!(
                "is {}x{}, the map expects {}x{}",
                src.width, src.height, map.src_size.0, map.src_size.1
            ),
        ));
    }
    dst.reshape(map.out_size.0, map.out_size.1, src.format);
    match src.format {
        PixelFormat::Gray8 => run::<1, 1>(map, src, dst),
        PixelFormat::GrayAlpha8 => run::<2, 1>(map, src, dst),
        PixelFormat::Rgb8 => run::<3, 1>(map, src, dst),
        PixelFormat::Rgba8 => run::<4, 1>(map, src, dst),
        PixelFormat::Gray16 => run::<1, 2>(map, src, dst),
        PixelFormat::GrayAlpha16 => run::<2, 2>(map, src, dst),
        PixelFormat::Rgb16 => run::<3, 2>(map, src, dst),
        PixelFormat::Rgba16 => run::<4, 2>(map, src, dst),
    }
    Ok(())
}

#[inline(always)]
fn read<const B: usize>(data: &[u8], off: usize) -> f32 {
    if B == 1 {
        data[off] as f32
    } else {
        u16::from_le_bytes([data[off], data[off + 1]]) as f32
    }
}

#[inline(always)]
fn write<const B: usize>(data: &mut [u8], off: usize, v: f32) {
    if B == 1 {
        data[off] = v as u8;
    } else {
        data[off..off + 2].copy_from_slice(&(v as u16).to_le_bytes());
    }
}

fn run<const C: usize, const B: usize>(map: &WarpMap, src: &Image, dst: &mut Image) {
    let out_w = map.out_size.0 as usize;
    let row_bytes = out_w * C * B;
    if row_bytes == 0 {
        return;
    }
    let (sw, sh) = (src.width as usize, src.height as usize);
    let src_row = sw * C * B;
    let max_value = if B == 1 { 255.0f32 } else { 65535.0 };
    let inv = map.inverse;
    let radial = map.radial;
    let (wmax, hmax) = ((sw - 1) as f64, (sh - 1) as f64);
    let data = &src.data;
    dst.data
        .par_chunks_mut(row_bytes * CPU_ROWS_PER_TASK)
        .enumerate()
        .for_each(|(task, chunk)| {
            for (r, row) in chunk.chunks_exact_mut(row_bytes).enumerate() {
                let y = (task * CPU_ROWS_PER_TASK + r) as f64;
                // Homogeneous source coordinates step linearly along the row.
                let base = Vector3::new(
                    inv[(0, 1)] * y + inv[(0, 2)],
                    inv[(1, 1)] * y + inv[(1, 2)],
                    inv[(2, 1)] * y + inv[(2, 2)],
                );
                let step = inv.column(0).into_owned();
                for x in 0..out_w {
                    let q = base + step * x as f64;
                    let px = &mut row[x * C * B..(x + 1) * C * B];
                    if q.z <= 0.0 {
                        px.fill(0);
                        continue;
                    }
                    let (mut sx, mut sy) = (q.x / q.z, q.y / q.z);
                    if let Some(m) = radial {
                        let nx = (sx - m.cx) / m.fx;
                        let ny = (sy - m.cy) / m.fy;
                        let disc = 1.0 - 4.0 * m.lambda * (nx * nx + ny * ny);
                        if disc < 0.0 {
                            px.fill(0);
                            continue;
                        }
                        let k = 2.0 / (1.0 + disc.sqrt());
                        sx = nx * k * m.fx + m.cx;
                        sy = ny * k * m.fy + m.cy;
                    }
                    if !(sx >= 0.0 && sy >= 0.0 && sx <= wmax && sy <= hmax) {
                        px.fill(0);
                        continue;
                    }
                    let x0 = sx as usize;
                    let y0 = sy as usize;
                    let x1 = (x0 + 1).min(sw - 1);
                    let y1 = (y0 + 1).min(sh - 1);
                    let fx = (sx - x0 as f64) as f32;
                    let fy = (sy - y0 as f64) as f32;
                    let o00 = y0 * src_row + x0 * C * B;
                    let o01 = y0 * src_row + x1 * C * B;
                    let o10 = y1 * src_row + x0 * C * B;
                    let o11 = y1 * src_row + x1 * C * B;
                    for c in 0..C {
                        let a = read::<B>(data, o00 + c * B);
                        let b = read::<B>(data, o01 + c * B);
                        let cc = read::<B>(data, o10 + c * B);
                        let d = read::<B>(data, o11 + c * B);
                        let top = a + (b - a) * fx;
                        let bottom = cc + (d - cc) * fx;
                        let v = (top + (bottom - top) * fy + 0.5)
                            .floor()
                            .clamp(0.0, max_value);
                        write::<B>(px, c * B, v);
                    }
                }
            }
        });
}
