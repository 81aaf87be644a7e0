//! The band planner of the GPU warp, on the CPU and on plain numbers (no device types): a frame
//! whose input or output exceeds the largest storage binding is split into bands of output rows,
//! each holding only the input rows it reads.
//!
//! The rows a band reads are bounded from the map's image of the band's border (sampled every
//! `BORDER_STEP` pixels, with `SOURCE_ROW_MARGIN` rows to spare either side): the map is a
//! homeomorphism, so the border's image bounds the band's. A band that does not fit is halved until
//! it does; a single output row that does not fit is an error. [`TileCost`] says what a band costs
//! (bytes per input and output pixel, which depend on the pixel type and the kernel) and
//! [`TileLimits`] what it may take (the binding size, the texture height).

use nalgebra::{Vector2, Vector3};

use super::WarpMap;
use crate::error::{Error, Result};

/// Sampling step (pixels) along a band's border when bounding its source rows.
const BORDER_STEP: u32 = 8;
/// Extra source rows kept above and below a band's computed source range.
const SOURCE_ROW_MARGIN: i64 = 2;

/// A band of output rows and the input rows it reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tile {
    /// First output row.
    pub out_row0: u32,
    /// Output rows.
    pub out_rows: u32,
    /// First input row held.
    pub src_row0: u32,
    /// Input rows held.
    pub src_rows: u32,
}

/// What a band costs on the device, in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TileCost {
    /// Bytes one input pixel takes on the device (after any expansion on upload).
    pub src_pixel_bytes: u64,
    /// Bytes the kernel may read past the last input byte of a band.
    pub src_tail_bytes: u64,
    /// Bytes per output pixel.
    pub out_pixel_bytes: u64,
    /// Output pixels are written in groups of this many (the last group of a band padded); at
    /// least 1.
    pub out_pixel_group: u64,
}

impl TileCost {
    /// Output bytes of `pixels` output pixels, rounded up to whole groups.
    pub fn out_bytes(&self, pixels: u64) -> u64 {
        let group = self.out_pixel_group.max(1);
        pixels.div_ceil(group) * group * self.out_pixel_bytes
    }

    /// Input bytes of `rows` input rows `width` pixels wide, tail included.
    pub fn src_bytes(&self, width: u32, rows: u32) -> u64 {
        rows as u64 * width as u64 * self.src_pixel_bytes + self.src_tail_bytes
    }
}

/// What one band may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TileLimits {
    /// Largest binding, bytes: a band's output, and its input rows with the tail, must each fit.
    pub max_binding_bytes: u64,
    /// Most input rows one band may hold.
    pub max_src_rows: u32,
}

/// Raw source position of output pixel (x, y) without the in-image test; `None` behind the camera
/// or outside the distortion model (then the whole frame may be needed).
fn unclamped_source(map: &WarpMap, x: f64, y: f64) -> Option<Vector2<f64>> {
    let q = map.inverse * Vector3::new(x, y, 1.0);
    if q.z <= 0.0 {
        return None;
    }
    map.distort(Vector2::new(q.x / q.z, q.y / q.z))
}

/// Input rows `(first, count)` that output rows `[r0, r1)` can read (the bounding box of the band's
/// border image, which bounds the band's image because the map is a homeomorphism).
fn source_rows(map: &WarpMap, r0: u32, r1: u32) -> (u32, u32) {
    let w = map.out_size.0;
    let src_h = map.src_size.1 as i64;
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut visit = |x: f64, y: f64| -> bool {
        match unclamped_source(map, x, y) {
            Some(s) => {
                lo = lo.min(s.y);
                hi = hi.max(s.y);
                true
            }
            None => false,
        }
    };
    let mut bounded = true;
    let last_row = (r1 - 1) as f64;
    let xs = (0..w)
        .step_by(BORDER_STEP as usize)
        .chain(std::iter::once(w - 1));
    for x in xs {
        bounded &= visit(x as f64, r0 as f64) && visit(x as f64, last_row);
    }
    let ys = (r0..r1)
        .step_by(BORDER_STEP as usize)
        .chain(std::iter::once(r1 - 1));
    for y in ys {
        bounded &= visit(0.0, y as f64) && visit((w - 1) as f64, y as f64);
    }
    if !bounded || !lo.is_finite() {
        return (0, src_h as u32);
    }
    let a = (lo.floor() as i64 - SOURCE_ROW_MARGIN).clamp(0, src_h - 1);
    let b = (hi.ceil() as i64 + SOURCE_ROW_MARGIN).clamp(0, src_h - 1);
    (a as u32, (b - a + 1) as u32)
}

/// Splits the frame of `map` into bands, in order of their first output row, that fit `limits`.
pub fn plan(map: &WarpMap, cost: &TileCost, limits: &TileLimits) -> Result<Vec<Tile>> {
    let mut tiles = Vec::new();
    plan_into(map, cost, limits, &mut tiles, &mut Vec::new())?;
    Ok(tiles)
}

/// [`plan`] into caller-owned vectors (no allocation once they have grown); `stack` is scratch.
pub fn plan_into(
    map: &WarpMap,
    cost: &TileCost,
    limits: &TileLimits,
    tiles: &mut Vec<Tile>,
    stack: &mut Vec<(u32, u32)>,
) -> Result<()> {
    tiles.clear();
    stack.clear();
    let max_binding = limits.max_binding_bytes;
    let (w, h) = map.out_size;
    stack.push((0u32, h));
    while let Some((r0, r1)) = stack.pop() {
        let rows = r1 - r0;
        let (s0, sn) = source_rows(map, r0, r1);
        let fits = cost.out_bytes(rows as u64 * w as u64) <= max_binding
            && cost.src_bytes(map.src_size.0, sn) <= max_binding
            && sn <= limits.max_src_rows;
        if fits {
            tiles.push(Tile {
                out_row0: r0,
                out_rows: rows,
                src_row0: s0,
                src_rows: sn,
            });
        } else if rows > 1 {
            let mid = r0 + rows / 2;
            stack.push((mid, r1));
            stack.push((r0, mid));
        } else {
            // What overflows is the input one row reads, not the row itself (a 16-bit panorama
            // wider than the largest texture, turned by the levelling, reads most of its rows).
            return Err(Error::DeviceLimit(format!(
                "one output row of this {}x{} frame ({} bytes) and the {sn} input rows it reads \
                 ({} bytes) do not fit the device's {max_binding}-byte storage binding and its \
                 {}-row limit; the CPU backend (--backend cpu) levels it",
                map.src_size.0,
                map.src_size.1,
                cost.out_bytes(w as u64),
                cost.src_bytes(map.src_size.0, sn),
                limits.max_src_rows
            )));
        }
    }
    tiles.sort_unstable_by_key(|t| t.out_row0);
    Ok(())
}

#[cfg(test)]
mod tests {
    use nalgebra::Matrix3;

    use super::*;
    use crate::geometry::{Camera, Distortion};

    /// Four bytes in and out a pixel, written four at a time, three words read past the end.
    const COST: TileCost = TileCost {
        src_pixel_bytes: 4,
        src_tail_bytes: 12,
        out_pixel_bytes: 4,
        out_pixel_group: 4,
    };

    fn limits(max_binding_bytes: u64) -> TileLimits {
        TileLimits {
            max_binding_bytes,
            max_src_rows: u32::MAX,
        }
    }

    /// A rotated, perspective homography: every output row reads many input rows.
    fn tilted(w: u32, h: u32) -> WarpMap {
        let (s, c) = 0.2f64.sin_cos();
        let hm = Matrix3::new(c, -s, 30.0, s, c, -20.0, 2e-4, -3e-4, 1.0);
        WarpMap::homography(&hm, (w, h), (w, h)).expect("map")
    }

    /// A tilted view through a barrel-distorted camera.
    fn distorted(w: u32, h: u32) -> WarpMap {
        let f = 0.9 * w as f64;
        let cam = Camera::new(
            w,
            h,
            f,
            f,
            0.52 * w as f64,
            0.47 * h as f64,
            Distortion::Division { lambda: -0.25 },
        )
        .expect("camera");
        let (s, c) = 0.1f64.sin_cos();
        let hm = Matrix3::new(c, -s, 10.0, s, c, 5.0, 1e-4, 2e-4, 1.0);
        WarpMap::correction(&cam, &hm, (w + 20, h + 10)).expect("map")
    }

    /// Checks a plan: the bands cover every output row exactly once, in order; each holds every
    /// input row its pixels sample (both rows of the bilinear taps); each fits the limits.
    fn check(map: &WarpMap, limits: &TileLimits, tiles: &[Tile]) {
        let (w, h) = map.out_size;
        let src_h = map.src_size.1;
        let mut next = 0;
        for t in tiles {
            assert_eq!(t.out_row0, next, "bands must tile the rows: {tiles:?}");
            assert!(t.out_rows > 0);
            next = t.out_row0 + t.out_rows;
            assert!(t.src_rows > 0 && t.src_row0 + t.src_rows <= src_h, "{t:?}");
            assert!(COST.out_bytes(t.out_rows as u64 * w as u64) <= limits.max_binding_bytes);
            assert!(COST.src_bytes(map.src_size.0, t.src_rows) <= limits.max_binding_bytes);
            assert!(t.src_rows <= limits.max_src_rows);
            for y in t.out_row0..next {
                for x in 0..w {
                    let Some(s) = map.source(x as f64, y as f64) else {
                        continue;
                    };
                    let top = s.y.floor() as u32;
                    let bottom = (top + 1).min(src_h - 1);
                    assert!(
                        t.src_row0 <= top && bottom < t.src_row0 + t.src_rows,
                        "output ({x}, {y}) reads rows {top}..={bottom}, outside {t:?}"
                    );
                }
            }
        }
        assert_eq!(next, h, "bands must reach the last row: {tiles:?}");
    }

    #[test]
    fn a_frame_within_the_limits_is_one_band_of_all_rows() {
        let map = WarpMap::homography(&Matrix3::identity(), (64, 48), (64, 48)).expect("map");
        let tiles = plan(&map, &COST, &limits(1 << 30)).expect("plan");
        assert_eq!(
            tiles,
            [Tile {
                out_row0: 0,
                out_rows: 48,
                src_row0: 0,
                src_rows: 48,
            }]
        );
    }

    /// Plans `map` under bindings of `rows` input rows of width `w`; there must be several bands, and
    /// they must pass [`check`].
    fn assert_banded(map: &WarpMap, w: u32, rows: &[u32]) {
        for &rows in rows {
            let lim = limits(COST.src_bytes(w, rows));
            let tiles = plan(map, &COST, &lim).expect("plan");
            assert!(
                tiles.len() > 1,
                "{rows} rows: expected bands, got {tiles:?}"
            );
            check(map, &lim, &tiles);
        }
    }

    #[test]
    fn tilted_frames_split_into_bands_that_cover_every_row_once_and_hold_what_they_read() {
        assert_banded(&tilted(320, 240), 320, &[100, 140, 180]);
    }

    #[test]
    fn distorted_frames_bands_hold_what_they_read() {
        assert_banded(&distorted(240, 180), 240, &[40, 90]);
    }

    #[test]
    fn the_row_limit_splits_bands_too() {
        let (w, h) = (320, 240);
        let map = tilted(w, h);
        let lim = TileLimits {
            max_binding_bytes: 1 << 30,
            max_src_rows: 70,
        };
        let tiles = plan(&map, &COST, &lim).expect("plan");
        assert!(tiles.len() > 1);
        check(&map, &lim, &tiles);
    }

    #[test]
    fn reused_vectors_give_the_same_plan() {
        let map = tilted(320, 240);
        let lim = limits(COST.src_bytes(320, 80));
        let (mut tiles, mut stack) = (Vec::new(), Vec::new());
        plan_into(&map, &COST, &limits(1 << 30), &mut tiles, &mut stack).expect("plan");
        plan_into(&map, &COST, &lim, &mut tiles, &mut stack).expect("plan");
        assert_eq!(tiles, plan(&map, &COST, &lim).expect("plan"));
    }

    #[test]
    fn a_row_beyond_the_binding_is_refused() {
        let map = tilted(320, 240);
        // Less than one output row (320 pixels of 4 bytes).
        let err = plan(&map, &COST, &limits(1000)).expect_err("must be refused");
        assert!(err.to_string().contains("1000-byte"), "{err}");
    }
}
