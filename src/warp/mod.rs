//! The fused undistortion + homography warp: the per-frame map (generated separately from its
//! application), its CPU twin, output canvases (same size, fit, crop), and [`Warper`], the engine
//! (GPU kernel or CPU twin) opened through the backend door.
//!
//! A [`WarpMap`] sends an output pixel back through `H^-1` to the undistorted input pixel, then through
//! the camera's forward lens model (undistorted ray -> raw pixel, closed form for every model:
//! division, radtan, equidistant) to the raw input pixel. [`warp_cpu_into`] applies it with
//! bilinear sampling, in parallel over rows; the GPU kernel (`shaders/warp.wgsl`, [`gpu`]) does the same
//! per pixel. Sources outside `[0, w-1] x [0, h-1]` give 0; a source within [`SOURCE_SLACK_PX`] of
//! that border is on it (the identity's column 0 maps to -1e-13, and was black). [`warp_cpu_tile`] makes one column tile
//! of the CPU twin's output alone, with the same bytes (detection undistorts only what it reads).

#[cfg(target_arch = "x86_64")]
mod avx2;
pub mod canvas;
#[cfg(feature = "gpu")]
pub mod gpu;
mod span;
pub mod tiles;

pub use span::{atan_nonneg_f32, atan_nonneg_f64, ATAN_POLY};
use span::{MapAt, SPAN};

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::backend::{Backend, BackendChoice};
use crate::error::{Error, Result};
use crate::geometry::lens;
use crate::geometry::{Camera, Distortion};
use crate::image::{Image, ImageView, ImageViewMut, PixelFormat, MAX_IMAGE_SIDE};

/// Condition number above which a homography counts as singular.
pub const MAX_HOMOGRAPHY_CONDITION: f64 = 1e10;
/// Largest output frame of a warp, in pixels: an RGBA8 frame of this size fills
/// [`crate::image::MAX_IMAGE_BYTES`], the most an image read may allocate.
pub const MAX_OUTPUT_PIXELS: u64 = crate::image::MAX_IMAGE_BYTES / 4;
/// How far outside the input's pixel centres `[0, w-1] x [0, h-1]` a source may fall and still be
/// sampled (at the border, clamped): a source that close is on the border to the map's precision
/// (an f32 coordinate up to 16384 is good to 2^-10 px, and the map adds a few such roundings), and
/// without it a correction whose border maps exactly onto the input's (the identity, a pure shift)
/// left its first or last column and row black: `-1e-13` is outside `[0, w-1]`. 1/128 px.
pub const SOURCE_SLACK_PX: f64 = 1.0 / 128.0;
/// [`SOURCE_SLACK_PX`] as the f32 maps use it.
const SLACK: f32 = SOURCE_SLACK_PX as f32;
/// Rows per parallel task of the CPU warp.
const CPU_ROWS_PER_TASK: usize = 8;

/// The input camera's lens model as a map applies it: the intrinsics, the distortion model and how
/// far out the forward model is used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LensModel {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// The distortion model (never [`Distortion::None`] here).
    pub distortion: Distortion,
    /// Largest squared undistorted normalised radius at which the forward model is applied
    /// ([`Camera::forward_reach_sq`]); an output pixel beyond it has no source.
    pub max_r2: f64,
}

/// The model kinds of the warp kernel (`MODEL` in `shaders/warp.wgsl`, an override constant fixed
/// when the pipeline is created): division (and none, as lambda 0), radtan, equidistant.
pub const MODEL_DIVISION: u32 = 0;
/// See [`MODEL_DIVISION`].
pub const MODEL_RADTAN: u32 = 1;
/// See [`MODEL_DIVISION`].
pub const MODEL_EQUIDISTANT: u32 = 2;

impl LensModel {
    /// The lens model of `camera` as a map applies it; `None` for an undistorted camera.
    pub fn of(camera: &Camera) -> Option<Self> {
        (!camera.distortion.is_identity()).then(|| LensModel {
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
            distortion: camera.distortion,
            max_r2: camera.forward_reach_sq(),
        })
    }

    /// The kernel's model kind.
    pub fn kind(&self) -> u32 {
        match self.distortion {
            Distortion::RadTan { .. } => MODEL_RADTAN,
            Distortion::Equidistant { .. } => MODEL_EQUIDISTANT,
            _ => MODEL_DIVISION,
        }
    }

    /// The model's coefficients as the kernel takes them: division `[lambda, 0 ...]`, radtan
    /// `[k1, k2, p1, p2, k3, k4, k5, k6]`, equidistant `[k1, k2, k3, k4, 0 ...]`.
    pub fn kernel_coefficients(&self) -> [f64; 8] {
        // (No allocation: maps are made per frame.)
        match self.distortion {
            Distortion::None => [0.0; 8],
            Distortion::Division { lambda } => [lambda, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Distortion::RadTan { coefficients, .. } => coefficients,
            Distortion::Equidistant {
                coefficients: [a, b, c, d],
            } => [a, b, c, d, 0.0, 0.0, 0.0, 0.0],
        }
    }
}

/// Output pixel -> raw input pixel, for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WarpMap {
    /// Output pixel -> undistorted input pixel (homogeneous), i.e. `H^-1`.
    pub inverse: Matrix3<f64>,
    /// The input camera's lens model, when the input is distorted.
    pub lens: Option<LensModel>,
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

/// Checks an output size against [`MAX_IMAGE_SIDE`] and [`MAX_OUTPUT_PIXELS`]; the error is the
/// setting `size` ("output size 100000x100000 is over the largest side 65536").
pub fn check_output_size((w, h): (u32, u32)) -> Result<()> {
    if w == 0 || h == 0 {
        return Err(Error::setting(
            "size",
            format!("output size {w}x{h} must be at least 1x1"),
        ));
    }
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(Error::setting(
            "size",
            format!("output size {w}x{h} is over the largest side {MAX_IMAGE_SIDE}"),
        ));
    }
    let pixels = u64::from(w) * u64::from(h);
    if pixels > MAX_OUTPUT_PIXELS {
        return Err(Error::setting(
            "size",
            format!(
                "output size {w}x{h} is {pixels} pixels, over the largest output of {MAX_OUTPUT_PIXELS} pixels"
            ),
        ));
    }
    Ok(())
}

/// Inverts a homography, refusing singular or non-finite ones. Neither the homography's scale
/// (`1e300 * I` is the identity) nor a translation by many pixels counts as singularity: the
/// condition number is that of `h` scaled to its largest entry (see [`invert_homography_between`]
/// for frames of known sizes).
pub fn invert_homography(h: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    invert_homography_between(h, (1, 1), (1, 1))
}

/// [`invert_homography`] for a homography from a `src_size` frame to an `out_size` one: the
/// condition number is taken where both frames span about `[0, 1]` (`S_out^-1 h S_in`, `S` scaling
/// by the frame's longer side), so a shift of the view by its own size is well conditioned, and
/// above [`MAX_HOMOGRAPHY_CONDITION`] the map is refused as singular.
pub fn invert_homography_between(
    h: &Matrix3<f64>,
    src_size: (u32, u32),
    out_size: (u32, u32),
) -> Result<Matrix3<f64>> {
    if h.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("homography", "has a non-finite entry"));
    }
    let largest = h.amax();
    if largest == 0.0 {
        return Err(Error::invalid("homography", "is all zeros"));
    }
    let scaled = h / largest;
    let frame = |(w, ht): (u32, u32)| {
        let s = f64::from(w.max(ht).max(1));
        Matrix3::new(s, 0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, 1.0)
    };
    let s_in = frame(src_size);
    let s_out_inv = frame(out_size)
        .try_inverse()
        .unwrap_or_else(Matrix3::identity);
    let normalised = s_out_inv * scaled * s_in;
    let sv = (normalised / normalised.amax()).singular_values();
    let (max, min) = (sv.max(), sv.min());
    if min.is_nan() || min <= 0.0 || max / min > MAX_HOMOGRAPHY_CONDITION {
        return Err(Error::invalid(
            "homography",
            format!(
                "is singular (condition number {:.3e})",
                max / min.max(f64::MIN_POSITIVE)
            ),
        ));
    }
    // The inverse of `h` as given where its scale is ordinary (the warp's bytes depend on it to the
    // last bit); of `h` scaled to its largest entry, and scaled so, where an f32 copy (the GPU's)
    // of it would overflow or underflow.
    let ordinary = |m: &Matrix3<f64>| (ORDINARY_SCALE.recip()..=ORDINARY_SCALE).contains(&m.amax());
    if let Some(inverse) = h.try_inverse().filter(|i| ordinary(h) && ordinary(i)) {
        return Ok(inverse);
    }
    let inverse = scaled
        .try_inverse()
        .ok_or_else(|| Error::invalid("homography", "is singular"))?;
    Ok(inverse / inverse.amax())
}

/// The largest entry of a homography (and of its inverse) inverted as given: beyond it, or below its
/// reciprocal, both are scaled to their largest entry first (f32 spans about 1e±38).
const ORDINARY_SCALE: f64 = 1e12;

/// The centre of a frame of `size`, pixels (pixel centres at whole coordinates).
pub fn frame_centre((w, h): (u32, u32)) -> Vector2<f64> {
    Vector2::new((f64::from(w) - 1.0) / 2.0, (f64::from(h) - 1.0) / 2.0)
}

/// Samples across the input (each way, corners included) whose side of the camera decides a
/// homography file's sign ([`input_behind`]).
const SIGN_SAMPLES: u32 = 17;

/// Whether `h` as given puts the whole input behind the camera (w <= 0 at every one of
/// [`SIGN_SAMPLES`]^2 points across it, and w < 0 at one): its sign is then taken to be a
/// file's arbitrary one (`-H` is `H`; an unnormalised DLT solve comes out negative half the time),
/// and flipped. A homography that puts part of the input in front keeps its sign, which then says
/// which part: a camera turned past 90° (`K R K^-1`) sees the part in front of it, not the part
/// behind, even where that leaves the input's centre out.
fn input_behind(h: &Matrix3<f64>, (w, ht): (u32, u32)) -> bool {
    let n = SIGN_SAMPLES - 1;
    let (mut front, mut behind) = (false, false);
    for j in 0..=n {
        for i in 0..=n {
            let p = Vector3::new(
                (f64::from(w) - 1.0) * f64::from(i) / f64::from(n),
                (f64::from(ht) - 1.0) * f64::from(j) / f64::from(n),
                1.0,
            );
            let z = (h * p).z;
            front |= z > 0.0;
            behind |= z < 0.0;
        }
    }
    behind && !front
}

impl WarpMap {
    /// A plain homography warp: `h` maps input pixel -> output pixel (no distortion).
    pub fn homography(
        h: &Matrix3<f64>,
        src_size: (u32, u32),
        out_size: (u32, u32),
    ) -> Result<Self> {
        check_output_size(out_size)?;
        check_size("input image", src_size)?;
        let mut inverse = invert_homography_between(h, src_size, out_size)?;
        if input_behind(h, src_size) {
            inverse = -inverse;
        }
        Ok(WarpMap {
            inverse,
            lens: None,
            src_size,
            out_size,
        })
    }

    /// A correction: `h12` maps the *undistorted* input pixel -> output pixel; the camera's lens
    /// model is undone in the same pass.
    pub fn correction(camera: &Camera, h12: &Matrix3<f64>, out_size: (u32, u32)) -> Result<Self> {
        Self::with_lens(
            LensModel::of(camera),
            (camera.width, camera.height),
            h12,
            out_size,
        )
    }

    /// [`WarpMap::correction`] with the camera's lens model made once ([`LensModel::of`]; its reach
    /// costs a scan of the image border, so a stream of frames makes it once).
    pub fn with_lens(
        lens: Option<LensModel>,
        src_size: (u32, u32),
        h12: &Matrix3<f64>,
        out_size: (u32, u32),
    ) -> Result<Self> {
        check_output_size(out_size)?;
        check_size("input image", src_size)?;
        Ok(WarpMap {
            inverse: invert_homography_between(h12, src_size, out_size)?,
            lens,
            src_size,
            out_size,
        })
    }

    /// Refuses an input whose size is not the one the map was made for, or whose buffer does not
    /// hold its samples ([`ImageView::check`]), and a map whose public fields were set to what its
    /// constructors refuse (an output size over the limits, [`check_output_size`]; a non-finite
    /// `inverse`).
    pub fn check_input<'a>(&self, src: impl Into<ImageView<'a>>) -> Result<()> {
        let src = src.into();
        check_output_size(self.out_size)?;
        if self.inverse.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "map",
                "its inverse homography has a non-finite entry",
            ));
        }
        src.check()?;
        if (src.width, src.height) != self.src_size {
            return Err(Error::invalid(
                "input image",
                format!(
                    "is {}x{}, the map expects {}x{}",
                    src.width, src.height, self.src_size.0, self.src_size.1
                ),
            ));
        }
        Ok(())
    }

    /// Checks `src` ([`WarpMap::check_input`]) and reshapes `dst` to the map's output with `src`'s
    /// pixel type, reusing its allocation.
    pub fn shape_output(&self, src: &ImageView<'_>, dst: &mut Image) -> Result<()> {
        self.check_input(*src)?;
        dst.try_reshape(self.out_size.0, self.out_size.1, src.format)
    }

    /// Checks `src` ([`WarpMap::check_input`]) and refuses an output that is not the map's size with
    /// `src`'s pixel type.
    pub fn check_output(&self, src: &ImageView<'_>, dst: &ImageViewMut<'_>) -> Result<()> {
        self.check_input(*src)?;
        dst.check()?;
        if (dst.width, dst.height) != self.out_size || dst.format != src.format {
            return Err(Error::invalid(
                "output image",
                format!(
                    "is {}x{} {}, the levelled frame is {}x{} {}",
                    dst.width,
                    dst.height,
                    dst.format.name(),
                    self.out_size.0,
                    self.out_size.1,
                    src.format.name()
                ),
            ));
        }
        Ok(())
    }

    /// Whether any output pixel has a source (a map that holds none would write a black frame):
    /// the pixels of [`crate::pipeline::valid_fraction`]'s grid first, then every pixel of the
    /// output's border (a view crossing the output crosses its border), then every output pixel (a
    /// view inside the output that falls between the grid's pixels, however small or thin; this
    /// scan runs only where the others found nothing, and stops at the first pixel with a source).
    pub fn shows_input(&self) -> bool {
        let (w, ht) = self.out_size;
        let on = |x: f64, y: f64| self.source(x, y).is_some();
        if crate::pipeline::grid_pixels((w, ht)).any(|(x, y)| on(x, y)) {
            return true;
        }
        let (wf, hf) = (f64::from(w) - 1.0, f64::from(ht) - 1.0);
        if (0..w).any(|x| on(f64::from(x), 0.0) || on(f64::from(x), hf))
            || (0..ht).any(|y| on(0.0, f64::from(y)) || on(wf, f64::from(y)))
        {
            return true;
        }
        (1..ht.saturating_sub(1))
            .into_par_iter()
            .any(|y| (1..w.saturating_sub(1)).any(|x| on(f64::from(x), f64::from(y))))
    }

    /// Undistorted input pixel -> raw input pixel (f64), `None` outside the model's domain.
    pub fn distort(&self, u: Vector2<f64>) -> Option<Vector2<f64>> {
        let Some(m) = self.lens else {
            return Some(u);
        };
        let n = Vector2::new((u.x - m.cx) / m.fx, (u.y - m.cy) / m.fy);
        if n.norm_squared() > m.max_r2 {
            return None;
        }
        let d = match m.distortion {
            Distortion::RadTan { coefficients, .. } => lens::radtan_forward(&coefficients, &n).0,
            Distortion::Equidistant { coefficients } => {
                lens::equidistant_forward(&coefficients, &n).0
            }
            Distortion::Division { lambda } => lens::division_forward(lambda, &n)?,
            Distortion::None => n,
        };
        Some(Vector2::new(d.x * m.fx + m.cx, d.y * m.fy + m.cy))
    }

    /// Raw input pixel sampled for output pixel (x, y), in f64 (the reference mapping), or `None` when
    /// it falls outside the input (by more than [`SOURCE_SLACK_PX`]; a source within it is clamped
    /// onto the border).
    pub fn source(&self, x: f64, y: f64) -> Option<Vector2<f64>> {
        let q = self.inverse * Vector3::new(x, y, 1.0);
        if q.z <= 0.0 {
            return None;
        }
        let s = self.distort(Vector2::new(q.x / q.z, q.y / q.z))?;
        let (w, h) = (self.src_size.0 as f64 - 1.0, self.src_size.1 as f64 - 1.0);
        let e = SOURCE_SLACK_PX;
        let inside = s.x >= -e && s.y >= -e && s.x <= w + e && s.y <= h + e;
        inside.then(|| Vector2::new(s.x.clamp(0.0, w), s.y.clamp(0.0, h)))
    }
}

/// Warps `src` through `map` on the CPU into a new image (the input's pixel type, the map's size).
pub fn warp_cpu<'a>(map: &WarpMap, src: impl Into<ImageView<'a>>) -> Result<Image> {
    let src = src.into();
    let mut dst = Image::new(0, 0, src.format);
    warp_cpu_into(map, src, &mut dst)?;
    Ok(dst)
}

/// Warps `src` through `map` on the CPU into `dst`, reusing its allocation.
pub fn warp_cpu_into<'a>(
    map: &WarpMap,
    src: impl Into<ImageView<'a>>,
    dst: &mut Image,
) -> Result<()> {
    let src = src.into();
    map.shape_output(&src, dst)?;
    warp_cpu_view(map, src, dst.view_mut())
}

/// Warps `src` through `map` on the CPU into a caller's buffer `dst`, which must already be the
/// map's output size with `src`'s pixel type ([`WarpMap::check_output`]).
pub fn warp_cpu_view<'a>(
    map: &WarpMap,
    src: impl Into<ImageView<'a>>,
    dst: ImageViewMut<'_>,
) -> Result<()> {
    let src = src.into();
    map.check_output(&src, &dst)?;
    let dst = dst.data;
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

/// Fractional bits of the CPU twin's bilinear weights.
const WEIGHT_BITS: u32 = 11;
const WEIGHT_ONE: u64 = 1 << WEIGHT_BITS;
const WEIGHT_HALF_SQ: u64 = 1 << (2 * WEIGHT_BITS - 1);

#[inline(always)]
fn sample_int<const B: usize>(data: &[u8], off: usize) -> u64 {
    if B == 1 {
        data[off] as u64
    } else {
        u16::from_le_bytes([data[off], data[off + 1]]) as u64
    }
}

#[inline(always)]
fn write_int<const B: usize>(data: &mut [u8], off: usize, v: u64) {
    if B == 1 {
        data[off] = v as u8;
    } else {
        data[off..off + 2].copy_from_slice(&(v as u16).to_le_bytes());
    }
}

/// Bilinear sampling of 8-bit pixels with SSE2 (part of every x86_64 CPU, so no detection is needed).
#[cfg(target_arch = "x86_64")]
mod sse2 {
    use std::arch::x86_64::*;

    use super::{WEIGHT_BITS, WEIGHT_ONE};

    /// The 2x2 neighbourhood at byte offset `o` (right neighbour present when `right`, lower row `dy`
    /// bytes on), blended with 11-bit weights; returns the pixel's samples packed little-endian.
    /// The caller guarantees `o + dy + 8 <= data.len()`.
    #[inline(always)]
    pub(super) fn bilinear_u8<const C: usize>(
        data: &[u8],
        o: usize,
        right: bool,
        dy: usize,
        wx: i32,
        wy: i32,
    ) -> u32 {
        assert!(o + dy + 8 <= data.len());
        let one = WEIGHT_ONE as i32;
        // SAFETY: the assert above keeps both 8-byte loads inside `data`; SSE2 is baseline on x86_64.
        unsafe {
            let zero = _mm_setzero_si128();
            let wxv = _mm_set1_epi32((wx << 16) | (one - wx));
            let row = |off: usize| -> __m128i {
                let v = _mm_unpacklo_epi8(
                    _mm_loadl_epi64(data.as_ptr().add(off) as *const __m128i),
                    zero,
                );
                let next = if !right {
                    v
                } else {
                    match C {
                        1 => _mm_srli_si128::<2>(v),
                        2 => _mm_srli_si128::<4>(v),
                        3 => _mm_srli_si128::<6>(v),
                        _ => _mm_srli_si128::<8>(v),
                    }
                };
                // (sample of this pixel, sample of its right neighbour) pairs -> horizontal blend.
                _mm_srai_epi32::<4>(_mm_madd_epi16(_mm_unpacklo_epi16(v, next), wxv))
            };
            let top = row(o);
            let bottom = row(o + dy);
            let wyv = _mm_set1_epi32((wy << 16) | (one - wy));
            let tb = _mm_unpacklo_epi16(_mm_packs_epi32(top, zero), _mm_packs_epi32(bottom, zero));
            let shift = 2 * WEIGHT_BITS as i32 - 4;
            let v = _mm_add_epi32(_mm_madd_epi16(tb, wyv), _mm_set1_epi32(1 << (shift - 1)));
            let v = _mm_srli_epi32::<{ 2 * WEIGHT_BITS as i32 - 4 }>(v);
            let packed = _mm_packus_epi16(_mm_packs_epi32(v, zero), zero);
            _mm_cvtsi128_si32(packed) as u32
        }
    }
}

/// Bilinear sampling of 8-bit pixels with NEON (part of every aarch64 CPU): the same integer steps
/// as [`sse2::bilinear_u8`] (11-bit weights, the horizontal blend shifted down by 4 bits, the
/// vertical one rounded off), so aarch64 gives the bytes x86_64 gives.
#[cfg(target_arch = "aarch64")]
mod neon {
    use std::arch::aarch64::*;

    use super::{WEIGHT_BITS, WEIGHT_ONE};

    /// `sse2::bilinear_u8` in NEON, its arguments and result alike.
    #[inline(always)]
    pub(super) fn bilinear_u8<const C: usize>(
        data: &[u8],
        o: usize,
        right: bool,
        dy: usize,
        wx: i32,
        wy: i32,
    ) -> u32 {
        assert!(o + dy + 8 <= data.len());
        let (one, wx, wy) = (WEIGHT_ONE as u32, wx as u32, wy as u32);
        // SAFETY: the assert above keeps both 8-byte loads inside `data`; NEON is baseline on
        // aarch64.
        unsafe {
            let row = |off: usize| -> uint32x4_t {
                let v = vmovl_u8(vld1_u8(data.as_ptr().add(off)));
                let own = vget_low_u16(v);
                let next = if !right {
                    own
                } else {
                    match C {
                        1 => vget_low_u16(vextq_u16::<1>(v, v)),
                        2 => vget_low_u16(vextq_u16::<2>(v, v)),
                        3 => vget_low_u16(vextq_u16::<3>(v, v)),
                        _ => vget_high_u16(v),
                    }
                };
                let sum = vmlal_n_u16(vmull_n_u16(own, (one - wx) as u16), next, wx as u16);
                vshrq_n_u32::<4>(sum)
            };
            let (top, bottom) = (row(o), row(o + dy));
            let v = vmlaq_n_u32(vmulq_n_u32(top, one - wy), bottom, wy);
            let v = vaddq_u32(v, vdupq_n_u32(1 << (2 * WEIGHT_BITS - 5)));
            let v = vshrq_n_u32::<{ 2 * WEIGHT_BITS as i32 - 4 }>(v);
            let narrow = vmovn_u32(v);
            let bytes = vmovn_u16(vcombine_u16(narrow, narrow));
            vget_lane_u32::<0>(vreinterpret_u32_u8(bytes))
        }
    }
}

/// The baseline vector 8-bit blend of the target (the same integer steps on each).
#[cfg(target_arch = "aarch64")]
use neon::bilinear_u8 as simd_bilinear_u8;
#[cfg(target_arch = "x86_64")]
use sse2::bilinear_u8 as simd_bilinear_u8;

/// Bytes 0 and 2 / 1 and 3 of a little-endian word, each in a 32-bit lane of a u64.
#[inline(always)]
fn spread(data: &[u8], off: usize) -> (u64, u64) {
    let w = u32::from_le_bytes([data[off], data[off + 1], data[off + 2], data[off + 3]]) as u64;
    (
        (w & 0xff) | ((w & 0xff_0000) << 16),
        ((w >> 8) & 0xff) | ((w >> 24) << 32),
    )
}

/// Bilinear on up to four 8-bit samples at once, two per u64 (32-bit lanes never overflow:
/// 255 * 2^22 + 2^21 < 2^32).
#[inline(always)]
fn swar_bilinear<const C: usize>(
    data: &[u8],
    o: usize,
    dx: usize,
    dy: usize,
    wx: u64,
    wy: u64,
    px: &mut [u8],
) {
    let (a0, a1) = spread(data, o);
    let (b0, b1) = spread(data, o + dx);
    let (c0, c1) = spread(data, o + dy);
    let (d0, d1) = spread(data, o + dy + dx);
    let (ix, iy) = (WEIGHT_ONE - wx, WEIGHT_ONE - wy);
    let half = WEIGHT_HALF_SQ | (WEIGHT_HALF_SQ << 32);
    let v0 = ((a0 * ix + b0 * wx) * iy + (c0 * ix + d0 * wx) * wy + half) >> (2 * WEIGHT_BITS);
    let v1 = ((a1 * ix + b1 * wx) * iy + (c1 * ix + d1 * wx) * wy + half) >> (2 * WEIGHT_BITS);
    let bytes = [v0 as u8, v1 as u8, (v0 >> 32) as u8, (v1 >> 32) as u8];
    px[..C].copy_from_slice(&bytes[..C]);
}

/// The map in f32, as the GPU kernel evaluates it (the 8-bit warp's).
type MapF32 = MapAt<f32>;

fn run<const C: usize, const B: usize>(map: &WarpMap, src: ImageView<'_>, dst: &mut [u8]) {
    run_with::<C, B>(map, src, dst, Simd::detect())
}

/// The instruction sets the CPU twin's row loop is compiled for; [`Simd::detect`] picks the widest
/// the CPU has at run time. Every variant computes the same IEEE operations in the same order
/// (no fused multiply-adds are formed), so all give the same bytes (a unit test checks it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Simd {
    /// The portable build (SSE2 on x86_64, NEON on aarch64: the targets' baselines).
    Baseline,
    /// AVX2 on x86_64: the map's per-span arithmetic eight lanes wide.
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Simd {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Simd::Avx2;
        }
        Simd::Baseline
    }
}

/// What every task of a CPU warp reads: the map in f32 (8-bit samples) and f64 (16-bit) and the
/// source frame.
struct Task<'a> {
    map: MapF32,
    map64: MapAt<f64>,
    data: &'a [u8],
    row_bytes: usize,
    sw: usize,
    sh: usize,
    src_row: usize,
    wmax: f32,
    hmax: f32,
    /// Every byte offset of the source fits in 32 bits.
    narrow: bool,
    /// The largest top-left byte offset whose 2x2 neighbourhood can be fetched as two 8-byte words
    /// inside the frame (`avx2::block`, `avx2::pair16`); `None` when offsets do not fit an `i32`.
    #[cfg(target_arch = "x86_64")]
    gather_limit: Option<usize>,
}

fn run_with<const C: usize, const B: usize>(
    map: &WarpMap,
    src: ImageView<'_>,
    dst: &mut [u8],
    simd: Simd,
) {
    let out_w = map.out_size.0 as usize;
    let row_bytes = out_w * C * B;
    if row_bytes == 0 {
        return;
    }
    let t = Task::new(map, &src, row_bytes);
    dst.par_chunks_mut(row_bytes * CPU_ROWS_PER_TASK)
        .enumerate()
        .for_each(|(task, chunk)| match simd {
            Simd::Baseline => task_rows::<C, B, false>(&t, task, chunk),
            // SAFETY: `Simd::Avx2` is only made when the CPU reports AVX2.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe { task_rows_avx2::<C, B>(&t, task, chunk) },
        });
}

impl<'a> Task<'a> {
    fn new(map: &WarpMap, src: &ImageView<'a>, row_bytes: usize) -> Self {
        let (c, b) = (
            src.format.channels() as usize,
            src.format.bytes_per_channel() as usize,
        );
        let (sw, sh) = (src.width as usize, src.height as usize);
        Task {
            map: MapF32::new(map),
            map64: MapAt::new(map),
            data: src.data,
            row_bytes,
            sw,
            sh,
            src_row: sw * c * b,
            wmax: (sw - 1) as f32,
            hmax: (sh - 1) as f32,
            narrow: u32::try_from(src.data.len()).is_ok(),
            // A fetch reads 8 bytes at the offset, one pixel (at most 8 bytes) right of it, and a
            // row below both (the 16-bit pairs; the 8-bit blocks read one row and 8 bytes).
            #[cfg(target_arch = "x86_64")]
            gather_limit: (i32::try_from(src.data.len()).is_ok())
                .then(|| src.data.len().checked_sub(sw * c * b + 8 * b))
                .flatten(),
        }
    }
}

/// Width of the column tiles [`warp_cpu_tile`] makes, output pixels: the span the CPU twin maps at
/// once.
pub const TILE_SPAN: usize = SPAN;

/// Output rows `y0 .. y0 + rows` of the column tile that starts at output pixel `x0` (a multiple of
/// [`TILE_SPAN`]) and is `min(TILE_SPAN, width - x0)` pixels wide, into `out` (those rows of the
/// tile, tightly packed): exactly the bytes [`warp_cpu_view`] writes there. Detection undistorts
/// only the tiles its segment follower reads.
pub fn warp_cpu_tile<'a>(
    map: &WarpMap,
    src: impl Into<ImageView<'a>>,
    (x0, y0): (usize, usize),
    rows: usize,
    out: &mut [u8],
) -> Result<()> {
    let src = src.into();
    map.check_input(src)?;
    let (out_w, out_h) = (map.out_size.0 as usize, map.out_size.1 as usize);
    let px = src.format.bytes_per_pixel() as usize;
    if x0 % TILE_SPAN != 0 || x0 >= out_w || y0 + rows > out_h {
        return Err(Error::invalid(
            "warp tile",
            format!("tile at ({x0}, {y0}) with {rows} rows is not a span tile of the {out_w}x{out_h} output"),
        ));
    }
    let tile_w = TILE_SPAN.min(out_w - x0);
    if out.len() != tile_w * rows * px {
        return Err(Error::invalid(
            "warp tile",
            format!("buffer of {} bytes for {tile_w}x{rows} pixels", out.len()),
        ));
    }
    match src.format {
        PixelFormat::Gray8 => tile::<1, 1>(map, src, (x0, y0), out),
        PixelFormat::GrayAlpha8 => tile::<2, 1>(map, src, (x0, y0), out),
        PixelFormat::Rgb8 => tile::<3, 1>(map, src, (x0, y0), out),
        PixelFormat::Rgba8 => tile::<4, 1>(map, src, (x0, y0), out),
        PixelFormat::Gray16 => tile::<1, 2>(map, src, (x0, y0), out),
        PixelFormat::GrayAlpha16 => tile::<2, 2>(map, src, (x0, y0), out),
        PixelFormat::Rgb16 => tile::<3, 2>(map, src, (x0, y0), out),
        PixelFormat::Rgba16 => tile::<4, 2>(map, src, (x0, y0), out),
    }
    Ok(())
}

fn tile<const C: usize, const B: usize>(
    map: &WarpMap,
    src: ImageView<'_>,
    at: (usize, usize),
    out: &mut [u8],
) {
    let t = Task::new(map, &src, map.out_size.0 as usize * C * B);
    match Simd::detect() {
        Simd::Baseline => tile_rows::<C, B, false>(&t, at, out),
        // SAFETY: `Simd::Avx2` is only made when the CPU reports AVX2.
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => unsafe { tile_rows_avx2::<C, B>(&t, at, out) },
    }
}

/// [`tile_rows`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tile_rows_avx2<const C: usize, const B: usize>(
    t: &Task<'_>,
    at: (usize, usize),
    out: &mut [u8],
) {
    tile_rows::<C, B, true>(t, at, out)
}

/// The rows of one column tile (see [`warp_cpu_tile`]): the spans the whole-frame warp computes
/// for the same pixels, so the same bytes.
#[inline(always)]
fn tile_rows<const C: usize, const B: usize, const AVX2: bool>(
    t: &Task<'_>,
    (x0, y0): (usize, usize),
    out: &mut [u8],
) {
    let mut s = SpanScratch::new();
    let tile_bytes = (t.row_bytes - x0 * C * B).min(SPAN * C * B);
    for (r, row) in out.chunks_exact_mut(tile_bytes).enumerate() {
        span_pixels::<C, B, AVX2>(t, x0, (y0 + r) as f32, row, &mut s);
    }
}

/// [`task_rows`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn task_rows_avx2<const C: usize, const B: usize>(t: &Task<'_>, task: usize, chunk: &mut [u8]) {
    task_rows::<C, B, true>(t, task, chunk)
}

/// Scratch of one span: source positions, their fixed-point form and whether each has a source.
/// 8-bit samples: f32 positions, `fixed_x`/`fixed_y` in [`WEIGHT_BITS`] fixed point. 16-bit
/// samples: f64 positions, `fixed_x`/`fixed_y` their whole pixels and `wx`/`wy` their fractions.
struct SpanScratch {
    sx: [f32; SPAN],
    sy: [f32; SPAN],
    sx64: [f64; SPAN],
    sy64: [f64; SPAN],
    fixed_x: [i32; SPAN],
    fixed_y: [i32; SPAN],
    wx: [f32; SPAN],
    wy: [f32; SPAN],
    inside: [bool; SPAN],
    /// Byte offset of each pixel's top-left source sample (frames under 4 GiB: see `Task::narrow`).
    offset: [u32; SPAN],
}

impl SpanScratch {
    fn new() -> Self {
        SpanScratch {
            sx: [0.0; SPAN],
            sy: [0.0; SPAN],
            sx64: [0.0; SPAN],
            sy64: [0.0; SPAN],
            fixed_x: [0; SPAN],
            fixed_y: [0; SPAN],
            wx: [0.0; SPAN],
            wy: [0.0; SPAN],
            inside: [false; SPAN],
            offset: [0; SPAN],
        }
    }
}

/// One task's rows of the CPU warp: `chunk` holds output rows `task * CPU_ROWS_PER_TASK ..`.
/// The rows are walked in column tiles one span wide, so the source rows a tilted map reads for a
/// span stay in L1 from one output row to the next (with the eight-pixel AVX2 blend, whose time is
/// the fetches, this took 12 MP RGB8 from 27 to 23-24 ms; with the per-pixel blend it had made no
/// difference). Taller tasks measured slower (12 rows 26 ms, 16 rows 28 ms).
#[inline(always)]
fn task_rows<const C: usize, const B: usize, const AVX2: bool>(
    t: &Task<'_>,
    task: usize,
    chunk: &mut [u8],
) {
    let mut s = SpanScratch::new();
    let rows = chunk.len() / t.row_bytes;
    let span_bytes = SPAN * C * B;
    for first in (0..t.row_bytes).step_by(span_bytes) {
        let end = (first + span_bytes).min(t.row_bytes);
        for r in 0..rows {
            let y = (task * CPU_ROWS_PER_TASK + r) as f32;
            let out = &mut chunk[r * t.row_bytes + first..r * t.row_bytes + end];
            span_pixels::<C, B, AVX2>(t, first / (C * B), y, out, &mut s);
        }
    }
}

/// Output pixels `x0 ..` of row `y` into `out` (at most [`SPAN`] pixels).
#[inline(always)]
fn span_pixels<const C: usize, const B: usize, const AVX2: bool>(
    t: &Task<'_>,
    x0: usize,
    y: f32,
    out: &mut [u8],
    s: &mut SpanScratch,
) {
    if B == 2 {
        positions16::<C>(t, x0, y, s);
    } else {
        positions8::<C, B>(t, x0, y, s);
    }
    let done = blend_blocks::<C, B, AVX2>(t, s, out);
    for (j, px) in out[done * C * B..].chunks_exact_mut(C * B).enumerate() {
        pixel::<C, B>(t, s, done + j, px);
    }
}

/// The span's source positions for 8-bit samples: the f32 map, in [`WEIGHT_BITS`] fixed point.
#[inline(always)]
fn positions8<const C: usize, const B: usize>(
    t: &Task<'_>,
    x0: usize,
    y: f32,
    s: &mut SpanScratch,
) {
    t.map.span(x0, y, &mut s.sx, &mut s.sy);
    // Fixed-point source positions for the whole span at once (branch-free, so it runs as wide as
    // the build allows): coordinate error 2^-12 px, value error < 0.07 levels.
    for i in 0..SPAN {
        let (x, yy) = (s.sx[i], s.sy[i]);
        // `&` not `&&`: no branch. NaN fails every comparison. Within the slack, on the border.
        let ok = (x >= -SLACK) & (yy >= -SLACK) & (x <= t.wmax + SLACK) & (yy <= t.hmax + SLACK);
        // Selects, not `clamp` (its assert on the bounds kept the loop from vectorising: 12 MP
        // RGB8 went from 31 to 54 ms).
        let x = if x < 0.0 {
            0.0
        } else if x > t.wmax {
            t.wmax
        } else {
            x
        };
        let yy = if yy < 0.0 {
            0.0
        } else if yy > t.hmax {
            t.hmax
        } else {
            yy
        };
        let (x, yy) = if ok { (x, yy) } else { (0.0, 0.0) };
        // SAFETY: after the select both coordinates lie in [0, 2^16], so both products lie in
        // [0, 2^27) and convert to i32 exactly.
        unsafe {
            s.fixed_x[i] = (x * WEIGHT_ONE as f32 + 0.5).to_int_unchecked::<i32>();
            s.fixed_y[i] = (yy * WEIGHT_ONE as f32 + 0.5).to_int_unchecked::<i32>();
        }
        s.inside[i] = ok;
    }
    if t.narrow {
        // The top-left samples' byte offsets in 32-bit lanes, as wide as the fixed-point pass.
        let (row, px) = (t.src_row as u32, (C * B) as u32);
        for i in 0..SPAN {
            let (xi, yi) = (s.fixed_x[i] as u32, s.fixed_y[i] as u32);
            s.offset[i] = (yi >> WEIGHT_BITS) * row + (xi >> WEIGHT_BITS) * px;
        }
    }
}

/// The span's source positions for 16-bit samples: the f64 map, each position's whole pixel and
/// its fraction (as f32: 2^-24 px) apart. An f32 position 4000 px out is only good to 2^-12 px, and
/// 11-bit weights to 2^-12 more: a full-contrast edge of 16-bit samples came out 25 levels off.
#[inline(always)]
fn positions16<const C: usize>(t: &Task<'_>, x0: usize, y: f32, s: &mut SpanScratch) {
    t.map64.span(x0, f64::from(y), &mut s.sx64, &mut s.sy64);
    let (wmax, hmax) = (f64::from(t.wmax), f64::from(t.hmax));
    for i in 0..SPAN {
        let (x, yy) = (s.sx64[i], s.sy64[i]);
        let ok = (x >= -SOURCE_SLACK_PX)
            & (yy >= -SOURCE_SLACK_PX)
            & (x <= wmax + SOURCE_SLACK_PX)
            & (yy <= hmax + SOURCE_SLACK_PX);
        let x = if x < 0.0 {
            0.0
        } else if x > wmax {
            wmax
        } else {
            x
        };
        let yy = if yy < 0.0 {
            0.0
        } else if yy > hmax {
            hmax
        } else {
            yy
        };
        let (x, yy) = if ok { (x, yy) } else { (0.0, 0.0) };
        let (fx, fy) = (x.floor(), yy.floor());
        // SAFETY: after the select both lie in [0, 2^16], so convert to i32 exactly (`as` would
        // check for NaN and saturate, which kept the loop from vectorising: 82 -> 55 ms on 12 MP
        // RGB16).
        unsafe {
            s.fixed_x[i] = fx.to_int_unchecked::<i32>();
            s.fixed_y[i] = fy.to_int_unchecked::<i32>();
        }
        s.wx[i] = (x - fx) as f32;
        s.wy[i] = (yy - fy) as f32;
        s.inside[i] = ok;
    }
    if t.narrow {
        let (row, px) = (t.src_row as u32, (2 * C) as u32);
        for i in 0..SPAN {
            s.offset[i] = s.fixed_y[i] as u32 * row + s.fixed_x[i] as u32 * px;
        }
    }
}

/// Blends the span's pixels from its start in groups where the build has a group blend (AVX2 on
/// x86_64: 8-bit pixels eight at a time, 16-bit pixels two at a time); returns how many it did (a
/// whole number of groups), the rest are left to [`pixel`].
#[inline(always)]
fn blend_blocks<const C: usize, const B: usize, const AVX2: bool>(
    t: &Task<'_>,
    s: &SpanScratch,
    out: &mut [u8],
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if AVX2 && C <= 4 {
        // SAFETY (both): `AVX2` is only set by `task_rows_avx2`, which runs on CPUs with AVX2;
        // `gather_limit` is made in `run_with` for this frame; the loop below keeps `i + n <= SPAN`.
        return match B {
            1 => groups::<C, B>(t, s, out, avx2::BLOCK, |i, group| unsafe {
                avx2::block::<C>(t, s, i, group)
            }),
            _ => groups::<C, B>(t, s, out, avx2::PAIR, |i, group| unsafe {
                avx2::pair16::<C>(t, s, i, group)
            }),
        };
    }
    let _ = (t, s, out);
    0
}

/// The whole groups of `n` pixels at the span's start, each through `blend(first pixel, its bytes)`,
/// or one pixel at a time where that declines; returns the pixels done.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn groups<const C: usize, const B: usize>(
    t: &Task<'_>,
    s: &SpanScratch,
    out: &mut [u8],
    n: usize,
    mut blend: impl FnMut(usize, &mut [u8]) -> bool,
) -> usize {
    let px = C * B;
    let done = out.len() / px / n * n;
    for (g, group) in out[..done * px].chunks_exact_mut(n * px).enumerate() {
        if !blend(g * n, group) {
            for (j, one) in group.chunks_exact_mut(px).enumerate() {
                pixel::<C, B>(t, s, g * n + j, one);
            }
        }
    }
    done
}

/// Output pixel `i` of the span in `s` into `px`, blended alone.
#[inline(always)]
fn pixel<const C: usize, const B: usize>(t: &Task<'_>, s: &SpanScratch, i: usize, px: &mut [u8]) {
    let data = t.data;
    if !s.inside[i] {
        px.fill(0);
        return;
    }
    if B == 2 {
        pixel16::<C>(t, s, i, px);
        return;
    }
    let (xi, yi) = (s.fixed_x[i] as usize, s.fixed_y[i] as usize);
    let (x0, y0) = (xi >> WEIGHT_BITS, yi >> WEIGHT_BITS);
    let wx = (xi & (WEIGHT_ONE as usize - 1)) as u64;
    let wy = (yi & (WEIGHT_ONE as usize - 1)) as u64;
    let dx = if x0 + 1 < t.sw { C * B } else { 0 };
    let dy = if y0 + 1 < t.sh { t.src_row } else { 0 };
    let o = if t.narrow {
        s.offset[i] as usize
    } else {
        y0 * t.src_row + x0 * C * B
    };
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    if B == 1 && o + dy + 8 <= data.len() {
        let v = simd_bilinear_u8::<C>(data, o, dx != 0, dy, wx as i32, wy as i32);
        px[..C].copy_from_slice(&v.to_le_bytes()[..C]);
        return;
    }
    if B == 1 && C >= 2 && o + dy + dx + 4 <= data.len() {
        swar_bilinear::<C>(data, o, dx, dy, wx, wy, px);
        return;
    }
    let top = &data[o..o + dx + C * B];
    let bottom = &data[o + dy..o + dy + dx + C * B];
    for c in 0..C {
        let k = c * B;
        let a = sample_int::<B>(top, k);
        let b = sample_int::<B>(top, dx + k);
        let cc = sample_int::<B>(bottom, k);
        let d = sample_int::<B>(bottom, dx + k);
        let t = a * (WEIGHT_ONE - wx) + b * wx;
        let u = cc * (WEIGHT_ONE - wx) + d * wx;
        let v = (t * (WEIGHT_ONE - wy) + u * wy + WEIGHT_HALF_SQ) >> (2 * WEIGHT_BITS);
        write_int::<B>(px, k, v);
    }
}

/// Output pixel `i` of the span of 16-bit samples in `s` into `px` (which has a source): the f32
/// bilinear blend `(a (1 - wx) + b wx) (1 - wy) + (c (1 - wx) + d wx) wy` of its 2x2 neighbourhood,
/// rounded half up (`avx2::pair16` computes the same operations in the same order). Each sample is
/// exact in f32 and the blend is within 0.02 levels of the exact one.
#[inline(always)]
fn pixel16<const C: usize>(t: &Task<'_>, s: &SpanScratch, i: usize, px: &mut [u8]) {
    let data = t.data;
    let (x0, y0) = (s.fixed_x[i] as usize, s.fixed_y[i] as usize);
    let dx = if x0 + 1 < t.sw { C * 2 } else { 0 };
    let dy = if y0 + 1 < t.sh { t.src_row } else { 0 };
    let o = if t.narrow {
        s.offset[i] as usize
    } else {
        y0 * t.src_row + x0 * C * 2
    };
    let (wx, wy) = (s.wx[i], s.wy[i]);
    let (ix, iy) = (1.0 - wx, 1.0 - wy);
    let top = &data[o..o + dx + C * 2];
    let bottom = &data[o + dy..o + dy + dx + C * 2];
    let at = |row: &[u8], k: usize| f32::from(u16::from_le_bytes([row[k], row[k + 1]]));
    for c in 0..C {
        let k = c * 2;
        let upper = at(top, k) * ix + at(top, dx + k) * wx;
        let lower = at(bottom, k) * ix + at(bottom, dx + k) * wx;
        let v = upper * iy + lower * wy;
        px[k..k + 2].copy_from_slice(&((v + 0.5) as u16).to_le_bytes());
    }
}

/// The warp engine: the GPU kernel on a device, or the CPU twin. Built once, reused frame after frame.
#[non_exhaustive]
pub enum Warper {
    /// The CPU twin ([`warp_cpu_into`]).
    Cpu,
    /// The GPU kernel ([`gpu::GpuWarper`]).
    #[cfg(feature = "gpu")]
    Gpu(Box<gpu::GpuWarper>),
}

/// The limits a GPU warper that refuses what it cannot hold puts on frames ([`Warper::device_fit`]);
/// none on the CPU, nor where the CPU twin takes such a frame itself
/// ([`gpu::GpuWarperOptions::cpu_fallback`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceFit {
    limits: Option<tiles::TileLimits>,
}

impl DeviceFit {
    /// A fit with the device's limits of `limits`.
    #[cfg(feature = "gpu")]
    pub(crate) fn within(limits: tiles::TileLimits) -> Self {
        DeviceFit {
            limits: Some(limits),
        }
    }

    /// [`Error::DeviceLimit`] where the warper would refuse `map` on frames of `format` (one output
    /// row and the input rows it reads overflow the device), the same error it would give.
    pub fn check(&self, map: &WarpMap, format: PixelFormat) -> Result<()> {
        match &self.limits {
            #[cfg(feature = "gpu")]
            Some(limits) => gpu::check_fits(map, format, limits),
            _ => {
                let _ = (map, format);
                Ok(())
            }
        }
    }
}

impl Warper {
    /// The warp engine of an open backend (its pipelines are created here, once).
    pub fn on(backend: &Backend) -> Result<Self> {
        match backend {
            Backend::Cpu => Ok(Warper::Cpu),
            #[cfg(feature = "gpu")]
            Backend::Gpu(ctx) => Self::with_device(&ctx.device, &ctx.queue),
        }
    }

    /// The GPU kernel on the caller's device and queue.
    #[cfg(feature = "gpu")]
    pub fn with_device(device: &wgpu::Device, queue: &wgpu::Queue) -> Result<Self> {
        Ok(Warper::Gpu(Box::new(gpu::GpuWarper::new(device, queue)?)))
    }

    /// The warp engine of `backend` as `choice` opened it: with [`BackendChoice::Auto`] a frame the
    /// device cannot hold goes to the CPU twin instead of failing
    /// ([`gpu::GpuWarperOptions::cpu_fallback`]; counted in [`Warper::cpu_frames`]).
    pub fn for_choice(backend: &Backend, choice: BackendChoice) -> Result<Self> {
        Ok(Self::on(backend)?.falling_back_for(choice))
    }

    /// This engine with the CPU fallback [`BackendChoice::Auto`] asks for set (a no-op on the CPU):
    /// [`Warper::for_choice`], for a warper made some other way (on the caller's device).
    pub fn falling_back_for(self, choice: BackendChoice) -> Self {
        match self {
            #[cfg(feature = "gpu")]
            Warper::Gpu(mut g) => {
                g.set_cpu_fallback(choice == BackendChoice::Auto);
                Warper::Gpu(g)
            }
            cpu => {
                let _ = choice;
                cpu
            }
        }
    }

    /// What decides, apart from this engine, whether a frame fits it: a copy that a stage ahead of
    /// the warp checks each frame's map with ([`DeviceFit::check`]), so that a frame the device
    /// cannot hold fails alone, named, instead of stopping the stream it is in.
    pub fn device_fit(&self) -> DeviceFit {
        match self {
            Warper::Cpu => DeviceFit::default(),
            #[cfg(feature = "gpu")]
            Warper::Gpu(g) => g.device_fit(),
        }
    }

    /// How many frames the CPU twin warped because the GPU could not hold them (0 on the CPU).
    pub fn cpu_frames(&self) -> u64 {
        match self {
            Warper::Cpu => 0,
            #[cfg(feature = "gpu")]
            Warper::Gpu(g) => g.cpu_frames(),
        }
    }

    /// Applies `map` to `src` into `dst`, reusing `dst`'s allocation.
    pub fn warp_into<'a>(
        &mut self,
        map: &WarpMap,
        src: impl Into<ImageView<'a>>,
        dst: &mut Image,
    ) -> Result<()> {
        match self {
            Warper::Cpu => warp_cpu_into(map, src, dst),
            #[cfg(feature = "gpu")]
            Warper::Gpu(g) => g.warp_into(map, src, dst),
        }
    }

    /// Applies `map` to `src` into a caller's buffer `dst`, which must already be the map's output
    /// size with `src`'s pixel type ([`WarpMap::check_output`]).
    pub fn warp_view<'a>(
        &mut self,
        map: &WarpMap,
        src: impl Into<ImageView<'a>>,
        dst: ImageViewMut<'_>,
    ) -> Result<()> {
        match self {
            Warper::Cpu => warp_cpu_view(map, src, dst),
            #[cfg(feature = "gpu")]
            Warper::Gpu(g) => g.warp_view(map, src, dst),
        }
    }

    /// Applies `map` to `src` into a new image.
    pub fn warp<'a>(&mut self, map: &WarpMap, src: impl Into<ImageView<'a>>) -> Result<Image> {
        let src = src.into();
        let mut out = Image::new(0, 0, src.format);
        self.warp_into(map, src, &mut out)?;
        Ok(out)
    }

    /// Applies each map to its frame in order, pulling one `(map, frame)` at a time (frames may be
    /// owned; at most two are held); `sink` receives `(index, frame, warped frame)` as soon as each is
    /// done, the frame handed back for reuse. On the GPU the upload of frame n+1 overlaps the work on
    /// frame n. The warped frames are written into two buffers reused from frame to frame; see
    /// [`Warper::warp_stream_into`] to hand them out instead.
    pub fn warp_stream<I, T, F>(&mut self, frames: I, mut sink: F) -> Result<()>
    where
        I: IntoIterator<Item = (WarpMap, T)>,
        T: std::borrow::Borrow<Image>,
        F: FnMut(usize, T, &Image) -> Result<()>,
    {
        match self {
            Warper::Cpu => {
                let mut out = Image::new(0, 0, PixelFormat::Gray8);
                for (i, (map, frame)) in frames.into_iter().enumerate() {
                    warp_cpu_into(&map, frame.borrow(), &mut out)?;
                    sink(i, frame, &out)?;
                }
                Ok(())
            }
            #[cfg(feature = "gpu")]
            Warper::Gpu(g) => g.warp_stream(frames, sink),
        }
    }

    /// [`Warper::warp_stream`] with the warped frames written into buffers that `buffer` hands out
    /// (a caller's pool: any image, reshaped to the map's output and the frame's pixel type, its
    /// allocation reused when it is large enough) and handed to `sink` by value, so that a stage
    /// downstream can own them without a copy. At most two buffers are out at once on the GPU (the
    /// frame in flight and the next), one on the CPU.
    pub fn warp_stream_into<I, T, B, F>(
        &mut self,
        frames: I,
        mut buffer: B,
        mut sink: F,
    ) -> Result<()>
    where
        I: IntoIterator<Item = (WarpMap, T)>,
        T: std::borrow::Borrow<Image>,
        B: FnMut() -> Result<Image>,
        F: FnMut(usize, T, Image) -> Result<()>,
    {
        match self {
            Warper::Cpu => {
                for (i, (map, frame)) in frames.into_iter().enumerate() {
                    let mut out = buffer()?;
                    warp_cpu_into(&map, frame.borrow(), &mut out)?;
                    sink(i, frame, out)?;
                }
                Ok(())
            }
            #[cfg(feature = "gpu")]
            Warper::Gpu(g) => g.warp_stream_into(frames, buffer, sink),
        }
    }
}

/// The output buffers of a GPU stream whose sink borrows each levelled frame
/// ([`gpu::GpuWarper::warp_stream`]): each buffer comes back after the sink and serves a later frame.
#[cfg(feature = "gpu")]
#[derive(Default)]
pub(crate) struct Spares(std::cell::RefCell<Vec<Image>>);

#[cfg(feature = "gpu")]
impl Spares {
    /// A buffer given back earlier, or a new empty one.
    pub(crate) fn take(&self) -> Image {
        self.0
            .borrow_mut()
            .pop()
            .unwrap_or_else(|| Image::new(0, 0, PixelFormat::Gray8))
    }

    /// Lends `out` to `sink`, then keeps it for a later frame.
    pub(crate) fn lend(&self, out: Image, sink: impl FnOnce(&Image) -> Result<()>) -> Result<()> {
        let sunk = sink(&out);
        self.0.borrow_mut().push(out);
        sunk
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::level;
    use crate::synth;

    /// The variants of [`run_with`] this CPU can run.
    fn simd_variants() -> Vec<Simd> {
        #[cfg_attr(
            not(target_arch = "x86_64"),
            allow(unused_mut, reason = "only x86_64 has a second variant")
        )]
        let mut variants = vec![Simd::Baseline];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            variants.push(Simd::Avx2);
        }
        variants
    }

    /// An identity map reproduces the frame exactly in every variant, at every size around the
    /// eight-pixel blocks and the 64-pixel spans (a block's fetches reach one pixel right and one
    /// row down, which the last column and row must not need: their weights are 0, and blocks on
    /// the last row fall back to single pixels).
    #[test]
    fn an_identity_map_copies_the_frame_in_every_variant() {
        for (w, h) in [
            (1, 1),
            (1, 9),
            (7, 3),
            (8, 2),
            (9, 5),
            (63, 4),
            (64, 3),
            (65, 7),
            (200, 2),
        ] {
            let map = WarpMap::homography(&Matrix3::identity(), (w, h), (w, h)).expect("map");
            for format in PixelFormat::ALL {
                let mut src = Image::new(w, h, format);
                for (i, v) in src.data.iter_mut().enumerate() {
                    *v = (i * 7919 % 251) as u8 + 1;
                }
                for simd in simd_variants() {
                    let mut dst = Image::new(w, h, format);
                    run_any(&map, &src, &mut dst, simd);
                    assert!(
                        dst.data == src.data,
                        "{simd:?} changed a {w}x{h} {format:?} frame"
                    );
                }
            }
        }
    }

    /// Tilted-view correction maps of a small System 1 camera (`size`, the focal lengths scaled by
    /// `scale`, principal point `centre`) through each lens model, with a test frame of every pixel
    /// type for each: `(map, frame)` pairs.
    fn tilted_cases(size: (u32, u32), scale: f64, centre: (f64, f64)) -> Vec<(WarpMap, Image)> {
        let mut cam = synth::system1_camera(true);
        (cam.width, cam.height) = size;
        (cam.fx, cam.fy, cam.cx, cam.cy) = (cam.fx * scale, cam.fy * scale, centre.0, centre.1);
        let lenses = [
            Distortion::Division { lambda: -0.12 },
            Distortion::RadTan {
                coefficients: [-0.28, 0.09, 0.001, -0.0007, -0.01, 0.0, 0.0, 0.0],
                count: 5,
            },
            Distortion::Equidistant {
                coefficients: [0.02, -0.005, 0.001, 0.0],
            },
        ];
        let reading = synth::system1_readings()[2];
        let mut cases = Vec::new();
        for lens in lenses {
            cam.distortion = lens;
            let lv = level(&cam, &synth::system1_r_ic(), &reading, None, None).expect("level");
            let map = WarpMap::correction(&cam, &lv.h12, size).expect("map");
            for format in PixelFormat::ALL {
                let mut src = Image::new(size.0, size.1, format);
                for (i, v) in src.data.iter_mut().enumerate() {
                    *v = (i * 7919 % 251) as u8;
                }
                cases.push((map, src));
            }
        }
        cases
    }

    /// FNV-1a, 64 bits.
    fn fnv1a(bytes: &[u8]) -> u64 {
        bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
        })
    }

    /// The CPU twin gives the same bytes on every platform: the map is IEEE f32 (8-bit) or f64
    /// (16-bit, its arctangent [`atan_nonneg_f64`] of IEEE operations, not libm's) without fused
    /// operations, the 8-bit blend takes the same integer steps in SSE2 and AVX2 (x86_64), NEON
    /// (aarch64) and the portable paths at the frame's end, and the 16-bit blend the same f32 steps. The hashes below were made on x86_64 and
    /// hold on aarch64 (run under qemu). A deliberate change to the warp's arithmetic changes them:
    /// print the new ones with `--nocapture` and check them on both before replacing them.
    #[test]
    fn the_cpu_twin_gives_the_same_bytes_on_every_platform() {
        let hashes: Vec<u64> = tilted_cases((205, 154), 0.05, (101.7, 77.2))
            .iter()
            .map(|(map, src)| {
                let mut dst = Image::new(src.width, src.height, src.format);
                run_any(map, src, &mut dst, Simd::detect());
                fnv1a(&dst.data)
            })
            .collect();
        println!("hashes: {hashes:#018x?}");
        assert_eq!(
            hashes, PLATFORM_HASHES,
            "the warp's bytes changed (see the doc comment)"
        );
    }

    /// [`the_cpu_twin_gives_the_same_bytes_on_every_platform`]: per lens, per pixel type.
    const PLATFORM_HASHES: [u64; 24] = [
        0x76e9_f141_fa78_499a,
        0x54bc_a0e9_d85b_076c,
        0x5f31_3764_4619_6685,
        0xc0c6_efee_78b8_289f,
        0xc7cb_cfe7_a76c_77d5,
        0x6afc_bd30_5ac7_ffa6,
        0x13e5_f953_6bbb_0751,
        0x4404_07c2_8438_f156,
        0x1459_5899_268e_36ab,
        0x1b1b_a67d_d513_6adf,
        0xee44_e050_b721_bea6,
        0xb05e_f99c_39fc_9730,
        0x70d7_7da8_db2d_5837,
        0x5164_363d_ee9b_a320,
        0xb6a2_f1bf_156a_f2fb,
        0x5937_2bd8_e700_dcb5,
        0x43d9_7a16_5125_fb15,
        0xd5cb_e805_347e_52e7,
        0x5979_ff9d_de06_822d,
        0x10ac_554e_06ec_1a91,
        0xf218_e559_b8d1_493c,
        0xa50a_7c47_6c03_175f,
        0xfa0d_f7f5_e599_e2f4,
        0x72a8_b39e_5ed8_f65d,
    ];

    /// [`run_with`] for the pixel type of `src`.
    fn run_any(map: &WarpMap, src: &Image, dst: &mut Image, simd: Simd) {
        let run = match (src.format.channels(), src.format.bytes_per_channel()) {
            (1, 1) => run_with::<1, 1>,
            (2, 1) => run_with::<2, 1>,
            (3, 1) => run_with::<3, 1>,
            (4, 1) => run_with::<4, 1>,
            (1, _) => run_with::<1, 2>,
            (2, _) => run_with::<2, 2>,
            (3, _) => run_with::<3, 2>,
            _ => run_with::<4, 2>,
        };
        run(map, src.view(), &mut dst.data, simd);
    }

    /// Every compiled variant of the CPU twin's row loop gives the same bytes, for every pixel type
    /// and lens model (the issue-16 promise behind runtime dispatch).
    #[test]
    fn every_simd_variant_of_the_cpu_twin_gives_the_same_bytes() {
        let variants = simd_variants();
        for (map, src) in tilted_cases((327, 246), 0.08, (163.2, 122.9)) {
            let (format, lens) = (src.format, map.lens.map(|l| l.distortion));
            let outs: Vec<Vec<u8>> = variants
                .iter()
                .map(|&simd| {
                    let mut dst = Image::new(src.width, src.height, format);
                    run_any(&map, &src, &mut dst, simd);
                    dst.data
                })
                .collect();
            for (v, out) in variants.iter().zip(&outs) {
                assert!(
                    out == &outs[0],
                    "{v:?} differs from the baseline on {format:?}, {lens:?}"
                );
            }
            assert!(
                outs[0].iter().any(|&v| v != 0),
                "an empty warp proves nothing"
            );
        }
    }
}
