//! Plumb-line detection: raw gray frame -> Sobel gradients and Hough votes (GPU kernels or their
//! CPU twins) -> peaks -> segments along each peak, split at gaps and refitted to sub-pixel edge
//! points -> vanishing-point consensus -> plumb-line endpoints in raw (distorted) pixels, as the
//! observations file holds them.
//!
//! The lines are straight only in the undistorted frame, which lives on a canvas that holds all of
//! it. The frame itself is not undistorted (issue 16): the edges are found on the raw frame and
//! vote at their undistorted positions and orientations ([`edgemap`]); the segment follower reads
//! the undistorted canvas only along the peaks' lines, where [`LazyCanvas`] makes it tile by tile,
//! bit for bit the whole-frame warp's pixels. A camera without distortion votes on its frame
//! directly, as before.
//!
//! Two vote spaces (see [`hough`]): with a calibration and a reading the vertical vanishing point is
//! predicted and every plumb line passes through it (a one-dimensional pencil); without them a
//! (rho, theta) space restricted to lines near the image vertical, followed by a per-image
//! vanishing-point consensus that keeps the lines that agree.

pub mod consensus;
pub mod edgemap;
pub mod files;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod gradient;
pub mod hough;
pub mod overlay;
pub mod score;
pub mod segments;

use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::backend::{Backend, BackendChoice};
use crate::error::{Error, Result};
use crate::geometry::{Camera, Reading};
use crate::image::{Image, ImageView, PixelFormat};
use crate::warp::canvas::{plan_canvas, Canvas};
use crate::warp::{warp_cpu_tile, WarpMap, Warper, TILE_SPAN};
use std::sync::OnceLock;

use consensus::{vanishing_consensus, Agreement};
use edgemap::EdgeMap;
use hough::{EdgeGate, HoughParams, VoteSpace};
use segments::{
    dedupe, drop_ridge_siblings, peaks, segments_along_in, GrayFrame, GrayRows, Segment,
    SegmentOptions,
};

/// Segments whose middle lies this close to the raw frame's left or right border are the border
/// itself (image beside the undistorted frame's empty fill), pixels.
const FRAME_BORDER_PX: f64 = 4.0;
/// The widest band about the image vertical searched without a calibration, degrees.
const MAX_BAND_DEG: f64 = 60.0;

/// With a predicted vanishing point, the edge test's band is the largest angle between the image
/// vertical and the direction toward the point over the frame plus this, degrees.
const PENCIL_BAND_MARGIN_DEG: f64 = 5.0;
/// With a rough vanishing point (a starting mounting), the margin, degrees: the mounting may be
/// this far off about the optical axis.
pub const ROUGH_BAND_MARGIN_DEG: f64 = 15.0;
/// ... and at most this: the segment follower walks rows, one edge point a row, which holds for
/// lines up to 45° from the vertical; lines beyond it are found in the transposed frame.
pub const MAX_PENCIL_BAND_DEG: f64 = 45.0;

/// The smallest and the largest angle, radians, between the image vertical and the direction from
/// a point of the `size` canvas toward the vanishing point `v` (homogeneous canvas pixels), over a
/// grid of points.
fn pencil_slants(v: &Vector3<f64>, size: (u32, u32)) -> (f64, f64) {
    const GRID: u32 = 8;
    let (mut least, mut most): (f64, f64) = (std::f64::consts::FRAC_PI_2, 0.0);
    for i in 0..=GRID {
        for j in 0..=GRID {
            let p = Vector2::new(
                f64::from(size.0 - 1) * f64::from(i) / f64::from(GRID),
                f64::from(size.1 - 1) * f64::from(j) / f64::from(GRID),
            );
            let d = Vector2::new(v.x - p.x * v.z, v.y - p.y * v.z);
            if d.norm() > 0.0 {
                let a = d.x.abs().atan2(d.y.abs());
                (least, most) = (least.min(a), most.max(a));
            }
        }
    }
    (least, most)
}

/// The camera of the transposed frame (pixel (x, y) is (y, x)): `fx` and `fy`, `cx` and `cy`
/// swapped, and radtan's tangential `p1` and `p2` (the radial terms and the division and
/// equidistant models are symmetric in x and y).
fn transposed_camera(c: &Camera) -> Result<Camera> {
    let distortion = match c.distortion {
        crate::geometry::Distortion::RadTan {
            mut coefficients,
            count,
        } => {
            coefficients.swap(2, 3);
            crate::geometry::Distortion::RadTan {
                coefficients,
                count,
            }
        }
        d => d,
    };
    Camera::new(c.height, c.width, c.fy, c.fx, c.cy, c.cx, distortion)
}

/// `src` (gray, one byte a pixel) transposed into `dst` (its width its height), in 64-pixel
/// blocks so both sides stay in cache.
fn transpose_into(src: ImageView<'_>, dst: &mut Image) {
    const BLOCK: usize = 64;
    let (w, h) = (src.width as usize, src.height as usize);
    if (dst.width, dst.height, dst.format) != (src.height, src.width, PixelFormat::Gray8) {
        *dst = Image::new(src.height, src.width, PixelFormat::Gray8);
    }
    for y0 in (0..h).step_by(BLOCK) {
        for x0 in (0..w).step_by(BLOCK) {
            for y in y0..(y0 + BLOCK).min(h) {
                for x in x0..(x0 + BLOCK).min(w) {
                    dst.data[x * h + y] = src.data[y * w + x];
                }
            }
        }
    }
}

/// Detection settings. The defaults suit 8-bit photos from 1 to 50 MP; [`DetectOptions::for_frame`]
/// suits smaller frames too.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectOptions {
    /// Shortest plumb line kept, pixels (the paper's D): [`DEFAULT_MIN_LENGTH_PX`] by default,
    /// [`default_min_length_px`] of the frame in [`DetectOptions::for_frame`].
    pub min_length_px: f64,
    /// Smallest Sobel magnitude of an edge pixel (8-bit levels times 4: a 25-level step gives ~100).
    pub edge_threshold: f32,
    /// Lines within this angle of the image vertical are sought without a calibration, degrees.
    pub band_deg: f64,
    /// Half-width of each edge pixel's vote about its gradient angle, degrees.
    pub gate_deg: f64,
    /// Theta resolution of the (rho, theta) space, degrees.
    pub theta_step_deg: f64,
    /// Rho resolution, pixels.
    pub rho_step_px: f64,
    /// Bin width of the pencil space on its reference row, pixels.
    pub pencil_bin_px: f64,
    /// A peak needs at least this fraction of `min_length_px` votes.
    pub peak_vote_fraction: f64,
    /// Half-width of the search for edge points about a peak's line, pixels.
    pub search_px: f64,
    /// Longest run of rows without an edge point inside one segment.
    pub max_gap_rows: usize,
    /// Longest gap bridged where the edge's polarity flips across it, rows: a facade side whose
    /// contrast against a sky gradient fades to zero and changes sign stays one line.
    pub max_flip_gap_rows: usize,
    /// Hysteresis: an edge point continuing a tracked line needs this fraction of
    /// `edge_threshold` (one starting a line needs all of it).
    pub weak_edge_fraction: f64,
    /// Edge points farther than this from a segment's refitted line are dropped, pixels.
    pub refit_px: f64,
    /// A segment agrees with a vanishing point if both its endpoints lie within this distance of the
    /// line from its midpoint to the point, pixels.
    pub consensus_px: f64,
    /// ... and the angle between it and that line is at most this, degrees (binding for segments
    /// shorter than `consensus_px / sin(consensus_deg) * 2`: 115 px at the defaults).
    pub consensus_deg: f64,
    /// Most peaks followed per image (strongest first).
    pub max_peaks: usize,
    /// Largest frame read from a file by the detection jobs ([`files`]), pixels: a header claiming
    /// more is refused before decoding (and so is one whose size is not the camera's).
    pub max_pixels: u64,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            min_length_px: DEFAULT_MIN_LENGTH_PX,
            edge_threshold: 20.0,
            band_deg: 20.0,
            gate_deg: 2.5,
            theta_step_deg: 0.1,
            rho_step_px: 1.0,
            pencil_bin_px: 0.5,
            peak_vote_fraction: 0.4,
            search_px: 2.0,
            max_gap_rows: 5,
            max_flip_gap_rows: 60,
            weak_edge_fraction: 0.5,
            refit_px: 1.0,
            consensus_px: 1.0,
            consensus_deg: 1.0,
            max_peaks: 3000,
            max_pixels: crate::image::DEFAULT_MAX_MEGAPIXELS * 1_000_000,
        }
    }
}

/// The shortest minimum line length: twice the shortest line calibration takes
/// ([`crate::solve::MIN_LINE_LENGTH_PX`]), so that every segment detection keeps (at least three
/// quarters of the minimum, [`segments::corner_allowance_px`]) is one calibration can use.
pub const MIN_MIN_LENGTH_PX: f64 = 2.0 * crate::solve::MIN_LINE_LENGTH_PX;

/// The default shortest plumb line, pixels, on frames whose shorter side is at least
/// [`MIN_LENGTH_REFERENCE_SIDE_PX`].
pub const DEFAULT_MIN_LENGTH_PX: f64 = 60.0;
/// Shorter frame side from which on the default shortest line stays [`DEFAULT_MIN_LENGTH_PX`],
/// pixels (the demo's 1024 x 768 views); below it the default shrinks in proportion.
pub const MIN_LENGTH_REFERENCE_SIDE_PX: f64 = 768.0;
/// The smallest default shortest line, pixels, however small the frame.
pub const SMALLEST_DEFAULT_MIN_LENGTH_PX: f64 = 16.0;
const _: () = assert!(SMALLEST_DEFAULT_MIN_LENGTH_PX >= MIN_MIN_LENGTH_PX);

/// The default shortest plumb line for `width` x `height` frames, pixels: [`DEFAULT_MIN_LENGTH_PX`],
/// in proportion to the shorter side below [`MIN_LENGTH_REFERENCE_SIDE_PX`] (30 px at 512 x 384,
/// 37.5 at 640 x 480), never under [`SMALLEST_DEFAULT_MIN_LENGTH_PX`]. A fixed 60 px is a larger
/// share of a small frame: the demo's views at 512 x 384 kept 93 short lines that could not tell
/// two mountings apart, and at 30 px 590 that calibrate to 0.018°.
pub fn default_min_length_px(width: u32, height: u32) -> f64 {
    let shorter = width.min(height) as f64;
    (DEFAULT_MIN_LENGTH_PX * (shorter / MIN_LENGTH_REFERENCE_SIDE_PX).min(1.0))
        .max(SMALLEST_DEFAULT_MIN_LENGTH_PX)
}

impl DetectOptions {
    /// The defaults, with the shortest plumb line sized to `width` x `height` frames
    /// ([`default_min_length_px`]): what the command line uses where `--min-length` is not given.
    pub fn for_frame(width: u32, height: u32) -> Self {
        DetectOptions {
            min_length_px: default_min_length_px(width, height),
            ..DetectOptions::default()
        }
    }

    /// Checks the settings, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("min_length_px", "minimum line length", self.min_length_px),
            (
                "edge_threshold",
                "edge threshold",
                self.edge_threshold as f64,
            ),
            ("band_deg", "vertical band", self.band_deg),
            ("gate_deg", "gradient gate", self.gate_deg),
            ("theta_step_deg", "theta step", self.theta_step_deg),
            ("rho_step_px", "rho step", self.rho_step_px),
            ("pencil_bin_px", "pencil bin width", self.pencil_bin_px),
            ("search_px", "edge search half-width", self.search_px),
            ("refit_px", "refit rejection distance", self.refit_px),
            (
                "weak_edge_fraction",
                "weak edge fraction",
                self.weak_edge_fraction,
            ),
            ("consensus_px", "consensus distance", self.consensus_px),
            ("consensus_deg", "consensus angle", self.consensus_deg),
        ];
        for (field, what, v) in positive {
            if !v.is_finite() {
                return Err(Error::setting(
                    field,
                    format!("{what} must be a finite number > 0, got {v}"),
                ));
            }
            if v <= 0.0 {
                return Err(Error::setting(
                    field,
                    format!("{what} must be > 0, got {v}"),
                ));
            }
        }
        if self.min_length_px < MIN_MIN_LENGTH_PX {
            return Err(Error::setting(
                "min_length_px",
                format!(
                    "minimum line length must be at least {MIN_MIN_LENGTH_PX} px (a shorter \
                     segment has no direction to speak of, and calibration takes no line under \
                     {} px), got {}",
                    crate::solve::MIN_LINE_LENGTH_PX,
                    self.min_length_px
                ),
            ));
        }
        if self.weak_edge_fraction > 1.0 {
            return Err(Error::setting(
                "weak_edge_fraction",
                format!(
                    "weak edge fraction must be at most 1, got {}",
                    self.weak_edge_fraction
                ),
            ));
        }
        if self.search_px > segments::MAX_SEARCH_PX {
            return Err(Error::setting(
                "search_px",
                format!(
                    "edge search half-width must be at most {} px, got {}",
                    segments::MAX_SEARCH_PX,
                    self.search_px
                ),
            ));
        }
        if self.band_deg >= MAX_BAND_DEG {
            return Err(Error::setting(
                "band_deg",
                format!(
                    "vertical band must be below {MAX_BAND_DEG} degrees, got {}",
                    self.band_deg
                ),
            ));
        }
        Ok(())
    }

    /// How closely a plumb segment agrees with the vanishing point, from these settings.
    pub fn agreement(&self) -> Agreement {
        Agreement {
            px: self.consensus_px,
            sin_angle: self.consensus_deg.to_radians().sin(),
        }
    }

    /// The edge test of the gradient kernel and the vote gate, from these settings.
    pub fn gate(&self) -> EdgeGate {
        EdgeGate {
            threshold: self.edge_threshold,
            band: self.band_deg.to_radians() as f32,
            gate: self.gate_deg.to_radians() as f32,
        }
    }

    /// The segment follower's settings, from these settings (its gate is twice the vote gate, at
    /// least 5 degrees; the flip gap at least the plain gap).
    pub fn segment_options(&self) -> SegmentOptions {
        SegmentOptions {
            min_length_px: self.min_length_px,
            max_gap_rows: self.max_gap_rows,
            max_flip_gap_rows: self.max_flip_gap_rows.max(self.max_gap_rows),
            search_px: self.search_px,
            weak_threshold: self.edge_threshold as f64 * self.weak_edge_fraction,
            threshold: self.edge_threshold as f64,
            gate: (2.0 * self.gate_deg).max(5.0).to_radians(),
            refit_px: self.refit_px,
        }
    }
}

/// One detected line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectedLine {
    /// Endpoints `[x1, y1, x2, y2]` in raw (distorted) pixels.
    pub raw: [f64; 4],
    /// The segment in undistorted pixels.
    pub segment: Segment,
    /// Whether it agrees with the view's vertical vanishing point (kept as a plumb line).
    pub plumb: bool,
}

/// Time spent per stage, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimes {
    /// Gray conversion (the frame is not undistorted whole: the tiles the segment follower reads
    /// are made in `segments_ms`).
    pub gray_ms: f64,
    /// Gradients and votes, accumulator readback included.
    pub vote_ms: f64,
    /// Peaks, the undistorted tiles along them, segments, refits, consensus.
    pub segments_ms: f64,
}

/// What detection found in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Every segment found, plumb or not.
    pub lines: Vec<DetectedLine>,
    /// The vertical vanishing point the kept lines agree on (undistorted pixels, homogeneous).
    pub vanishing_point: Option<Vector3<f64>>,
    /// Stage timings.
    pub times: StageTimes,
}

impl Detection {
    /// The plumb lines' raw endpoints.
    pub fn plumb_lines(&self) -> Vec<[f64; 4]> {
        self.lines
            .iter()
            .filter(|l| l.plumb)
            .map(|l| l.raw)
            .collect()
    }
}

/// The side of the Sobel stencil: a frame narrower or shorter has no gradient, so no edges.
const SOBEL_SIDE: u32 = 3;

/// The vertical vanishing point predicted from a calibration and a reading: the image of the
/// geodetic up direction, `K R_ic^T R_i^T e_z` (eq. 1 inverted; undistorted pixels, homogeneous).
pub fn predicted_vanishing_point(
    camera: &Camera,
    r_ic: &Matrix3<f64>,
    reading: &Reading,
) -> Result<Vector3<f64>> {
    let up_c = (reading.rotation()? * r_ic).transpose() * Vector3::z();
    Ok(camera.k() * up_c)
}

/// 8-bit luma of any supported frame. 16-bit samples keep the top 8 of the bits the frame's largest
/// colour sample uses ([`significant_bits`]): the top byte of a frame that fills 16 bits, bits 4-11
/// of a 12-bit sensor's samples written unshifted into a 16-bit file (as machine-vision cameras'
/// Mono12 often is). Their top byte alone held 4 bits of the picture there, and detection found half
/// the lines of the same view in 8 bits (none in 10-bit data).
pub fn to_gray8<'a>(img: impl Into<ImageView<'a>>) -> Image {
    let img = img.into();
    let (c, b) = (
        img.format.channels() as usize,
        img.format.bytes_per_channel() as usize,
    );
    let shift = if b == 2 {
        significant_bits(&img).saturating_sub(8)
    } else {
        0
    };
    let sample = |px: &[u8], ch: usize| -> u32 {
        if b == 1 {
            px[ch] as u32
        } else {
            u16::from_le_bytes([px[ch * 2], px[ch * 2 + 1]]) as u32 >> shift
        }
    };
    let mut out = Image::new(img.width, img.height, PixelFormat::Gray8);
    out.data
        .par_iter_mut()
        .zip(img.data.par_chunks(c * b))
        .for_each(|(o, px)| {
            *o = match c {
                1 | 2 => sample(px, 0) as u8,
                // Rec. 601 luma in fixed point.
                _ => {
                    ((299 * sample(px, 0) + 587 * sample(px, 1) + 114 * sample(px, 2) + 500) / 1000)
                        as u8
                }
            };
        });
    out
}

/// How many bits the largest colour sample of a 16-bit frame uses (alpha not counted): 16 for a
/// frame that reaches 32768, 12 for a 12-bit sensor's samples written unshifted, 0 for a black one.
pub fn significant_bits(img: &ImageView<'_>) -> u32 {
    let c = img.format.channels() as usize;
    let colours = if c == 2 || c == 4 { c - 1 } else { c };
    let largest = img
        .data
        .par_chunks(c * 2)
        .map(|px| {
            (0..colours)
                .map(|ch| u16::from_le_bytes([px[ch * 2], px[ch * 2 + 1]]))
                .max()
                .unwrap_or(0)
        })
        .max()
        .unwrap_or(0);
    u16::BITS - largest.leading_zeros()
}

/// What computes the edges and votes: the CPU twins or the GPU kernels.
enum Voter {
    Cpu,
    #[cfg(feature = "gpu")]
    Gpu(Box<gpu::GpuDetector>),
}

impl Voter {
    fn on(backend: &Backend) -> Result<Self> {
        match backend {
            Backend::Cpu => Ok(Voter::Cpu),
            #[cfg(feature = "gpu")]
            Backend::Gpu(ctx) => Ok(Voter::Gpu(Box::new(gpu::GpuDetector::new(
                &ctx.device,
                &ctx.queue,
            )?))),
        }
    }
}

/// Detects plumb lines in frames of one camera. Built once; GPU pipelines and buffers are reused.
pub struct Detector {
    camera: Camera,
    options: DetectOptions,
    warper: Warper,
    voter: Voter,
    engine_name: String,
    fallback: Option<String>,
    undistort: WarpMap,
    /// Undistorted pixel -> canvas pixel (a translation: the canvas holds the whole undistorted frame).
    canvas: Matrix3<f64>,
    /// Raw edges -> canvas; `None` where the undistortion is the identity (no distortion).
    edge_map: Option<EdgeMap>,
    /// How far the raw frame's edge test widens its orientation band ([`EdgeMap::band_margin`]).
    band_margin: f32,
    gray: Image,
    undistorted: Image,
    /// The detector of the transposed frame (made when first needed), which finds the plumb lines
    /// of a camera rolled by more than 45° (portrait): the segment follower walks rows, and their
    /// lines are nearer the image horizontal than the vertical. On the CPU.
    transposed: Option<Box<Detector>>,
    /// The transposed gray frame.
    gray_t: Image,
}

/// Rows per tile of [`LazyCanvas`].
pub const LAZY_TILE_ROWS: usize = 8;

/// Detection's undistorted canvas, made tile by tile where the segment follower reads it: column
/// tiles [`TILE_SPAN`] wide and [`LAZY_TILE_ROWS`] tall through [`warp_cpu_tile`], so exactly the
/// pixels the whole-frame CPU warp gives. Along a 12 MP view's peaks the follower reads 13% (with a
/// predicted vanishing point) to 30% of the tiles.
pub struct LazyCanvas<'a> {
    map: &'a WarpMap,
    src: ImageView<'a>,
    tiles: Vec<OnceLock<Box<[u8]>>>,
    across: usize,
}

impl<'a> LazyCanvas<'a> {
    /// The canvas of `map` (one gray frame in, `src`), no tile made yet.
    pub fn new(map: &'a WarpMap, src: ImageView<'a>) -> Result<Self> {
        map.check_input(src)?;
        if src.format != PixelFormat::Gray8 {
            return Err(Error::invalid("detection frame", "must be 8-bit gray"));
        }
        let (w, h) = (map.out_size.0 as usize, map.out_size.1 as usize);
        let across = w.div_ceil(TILE_SPAN);
        let tiles = (0..across * h.div_ceil(LAZY_TILE_ROWS))
            .map(|_| OnceLock::new())
            .collect();
        Ok(LazyCanvas {
            map,
            src,
            tiles,
            across,
        })
    }

    /// Tiles made so far.
    pub fn tiles_made(&self) -> usize {
        self.tiles.iter().filter(|t| t.get().is_some()).count()
    }

    fn tile(&self, tx: usize, ty: usize) -> &[u8] {
        self.tiles[ty * self.across + tx].get_or_init(|| {
            let (w, h) = (self.map.out_size.0 as usize, self.map.out_size.1 as usize);
            let (x0, y0) = (tx * TILE_SPAN, ty * LAZY_TILE_ROWS);
            let rows = LAZY_TILE_ROWS.min(h - y0);
            let mut out = vec![0u8; TILE_SPAN.min(w - x0) * rows].into_boxed_slice();
            // The tile is inside the canvas and the source was checked in `new`, so this cannot
            // fail; were it to, the tile would stay black (no edges), never wrong pixels.
            if warp_cpu_tile(self.map, self.src, (x0, y0), rows, &mut out).is_err() {
                out.fill(0);
            }
            out
        })
    }
}

impl GrayRows for LazyCanvas<'_> {
    fn size(&self) -> (usize, usize) {
        (self.map.out_size.0 as usize, self.map.out_size.1 as usize)
    }

    fn row_into(&self, y: usize, x0: usize, out: &mut [u8]) {
        let w = self.map.out_size.0 as usize;
        let (ty, r) = (y / LAZY_TILE_ROWS, y % LAZY_TILE_ROWS);
        let mut x = x0;
        let end = x0 + out.len();
        while x < end {
            let tx = x / TILE_SPAN;
            let tile_x0 = tx * TILE_SPAN;
            let tile_w = TILE_SPAN.min(w - tile_x0);
            let take = (tile_x0 + tile_w).min(end) - x;
            let row = &self.tile(tx, ty)[r * tile_w..(r + 1) * tile_w];
            out[x - x0..x - x0 + take].copy_from_slice(&row[x - tile_x0..x - tile_x0 + take]);
            x += take;
        }
    }
}

impl Detector {
    /// A detector that opens its own backend (through [`Backend::open`]).
    pub fn new(camera: Camera, options: DetectOptions, backend: BackendChoice) -> Result<Self> {
        let opened = Backend::open(backend)?;
        let mut d = Self::on(camera, options, &opened.backend)?;
        d.fallback = opened.fallback;
        Ok(d)
    }

    /// A detector on an open backend.
    pub fn on(camera: Camera, options: DetectOptions, backend: &Backend) -> Result<Self> {
        Self::build(
            camera,
            options,
            (Warper::on(backend)?, Voter::on(backend)?),
            backend.describe(),
        )
    }

    /// A detector on the caller's device and queue.
    #[cfg(feature = "gpu")]
    pub fn with_device(
        camera: Camera,
        options: DetectOptions,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
    ) -> Result<Self> {
        let engines = (
            Warper::with_device(device, queue)?,
            Voter::Gpu(Box::new(gpu::GpuDetector::new(device, queue)?)),
        );
        Self::build(camera, options, engines, "gpu: caller's device".into())
    }

    fn build(
        camera: Camera,
        options: DetectOptions,
        (warper, voter): (Warper, Voter),
        engine_name: String,
    ) -> Result<Self> {
        options.validate()?;
        camera.validate("camera")?;
        // The undistorted frame on a canvas that holds all of it: with barrel distortion the raw
        // frame's edges undistort beyond the input's size, and lines there must not be lost.
        let (canvas, size) = plan_canvas(&camera, &Matrix3::identity(), Canvas::Fit)?;
        let undistort = WarpMap::correction(&camera, &canvas, size)?;
        let identity = undistort.lens.is_none()
            && undistort.inverse == Matrix3::identity()
            && undistort.out_size == undistort.src_size;
        let edge_map = if identity {
            None
        } else {
            Some(EdgeMap::new(&camera, &canvas)?)
        };
        let gate = options.gate();
        let band_margin = edge_map
            .as_ref()
            .map_or(0.0, |m| m.band_margin(gate.band + gate.gate));
        Ok(Detector {
            camera,
            options,
            warper,
            voter,
            engine_name,
            fallback: None,
            undistort,
            canvas,
            edge_map,
            band_margin,
            gray: Image::new(0, 0, PixelFormat::Gray8),
            undistorted: Image::new(0, 0, PixelFormat::Gray8),
            transposed: None,
            gray_t: Image::new(0, 0, PixelFormat::Gray8),
        })
    }

    /// Why `Auto` fell back to the CPU, if it did.
    pub fn fallback_reason(&self) -> Option<&str> {
        self.fallback.as_deref()
    }

    /// What runs the kernels ("cpu" or the adapter).
    pub fn engine_name(&self) -> String {
        self.engine_name.clone()
    }

    /// The settings.
    pub fn options(&self) -> &DetectOptions {
        &self.options
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Undistorted pixel -> pixel of the detection canvas ([`Detector::undistort`], [`LazyCanvas`]; a
    /// translation).
    pub fn canvas(&self) -> &Matrix3<f64> {
        &self.canvas
    }

    /// `frame` in gray, undistorted whole onto the canvas of [`Detector::canvas`] (detection
    /// itself only undistorts the tiles it reads: [`LazyCanvas`]).
    pub fn undistort<'a>(&mut self, frame: impl Into<ImageView<'a>>) -> Result<&Image> {
        let frame = frame.into();
        let gray = if frame.format == PixelFormat::Gray8 {
            frame
        } else {
            self.gray = to_gray8(frame);
            self.gray.view()
        };
        self.warper
            .warp_into(&self.undistort, gray, &mut self.undistorted)?;
        Ok(&self.undistorted)
    }

    /// Detects the plumb lines of `frame`; `predicted` is the vertical vanishing point when a
    /// calibration and a reading are known ([`predicted_vanishing_point`]).
    pub fn detect<'a>(
        &mut self,
        frame: impl Into<ImageView<'a>>,
        predicted: Option<Vector3<f64>>,
    ) -> Result<Detection> {
        self.detect_with(frame.into(), predicted, None)
    }

    /// Detects the plumb lines of `frame` where only a rough vertical vanishing point is known
    /// (from a starting mounting, `calibrate --initial`): no line is held to pass through it, but
    /// the band searched about the image vertical widens to the directions toward it (plus
    /// [`ROUGH_BAND_MARGIN_DEG`] for its error, at most [`MAX_PENCIL_BAND_DEG`]), so that a camera
    /// mounted rolled by 30° finds its plumb lines in the first round.
    pub fn detect_roughly<'a>(
        &mut self,
        frame: impl Into<ImageView<'a>>,
        rough: Vector3<f64>,
    ) -> Result<Detection> {
        self.detect_with(frame.into(), None, Some(rough))
    }

    fn detect_with(
        &mut self,
        frame: ImageView<'_>,
        predicted: Option<Vector3<f64>>,
        rough: Option<Vector3<f64>>,
    ) -> Result<Detection> {
        self.camera.check_size("frame", frame.width, frame.height)?;
        frame.check()?;
        if frame.width < SOBEL_SIDE || frame.height < SOBEL_SIDE {
            // No 3x3 gradient fits: no edge, on either engine (the GPU's kernel needs 3x3).
            return Ok(Detection {
                lines: Vec::new(),
                vanishing_point: None,
                times: StageTimes::default(),
            });
        }
        let t0 = Instant::now();
        // Gray frames are used as they are; others are converted once.
        let gray = if frame.format == PixelFormat::Gray8 {
            frame
        } else {
            self.gray = to_gray8(frame);
            self.gray.view()
        };
        if let Some(v) = predicted.or(rough) {
            if self.portrait(&v) {
                transpose_into(gray, &mut self.gray_t);
                return self.detect_transposed(predicted, rough);
            }
        }
        let t1 = Instant::now();
        let (w, h) = self.undistort.out_size;
        // The band about the image vertical: the setting, or wider to cover the directions toward a
        // vanishing point known exactly (plus a margin) or roughly (plus a larger one).
        let widened = |v: Vector3<f64>, margin_deg: f64| {
            let slant = pencil_slants(&(self.canvas * v), (w, h)).1 + margin_deg.to_radians();
            slant.min(MAX_PENCIL_BAND_DEG.to_radians())
        };
        let band = match (predicted, rough) {
            (Some(v), _) => widened(v, PENCIL_BAND_MARGIN_DEG),
            (None, Some(v)) => widened(v, ROUGH_BAND_MARGIN_DEG),
            (None, None) => 0.0,
        }
        .max(self.options.band_deg.to_radians());
        let space = match predicted.map(|v| self.canvas * v) {
            Some(v) => VoteSpace::pencil(w, h, [v.x, v.y, v.z], self.options.pencil_bin_px as f32),
            None => VoteSpace::rho_theta(
                w,
                h,
                band as f32,
                self.options.theta_step_deg.to_radians() as f32,
                self.options.rho_step_px as f32,
            ),
        };
        // The edges are the raw frame's (of the canvas itself without distortion), and the vote
        // takes them into the canvas through the edge map; the band of the edge test is widened by
        // the most the map turns a gradient. With a predicted vanishing point the band covers the
        // directions toward it over the frame (a camera rolled 30° has its plumb lines 30° off the
        // image vertical, outside the default band, and none were found).
        let (rw, rh) = (gray.width, gray.height);
        let mut gate = self.options.gate();
        if band > f64::from(gate.band) {
            gate.band = band as f32;
            gate.band += self
                .edge_map
                .as_ref()
                .map_or(0.0, |m| m.band_margin(gate.band + gate.gate));
        } else {
            gate.band += self.band_margin;
        }
        let mut params = HoughParams::new(&space, &gate, rw, rh);
        if let Some(m) = &self.edge_map {
            params = params.with_map(m);
        }
        let table = space.theta_table();
        let acc = match &mut self.voter {
            Voter::Cpu => {
                let edges = gradient::edges_cpu(gray.data, rw as usize, rh as usize, &params);
                hough::vote_cpu_mapped(
                    &edges,
                    gray.data,
                    &params,
                    &table,
                    space.cells(),
                    self.edge_map.as_ref(),
                )
            }
            #[cfg(feature = "gpu")]
            Voter::Gpu(kernels) => kernels.vote_mapped(
                gray.data,
                rw,
                rh,
                &params,
                &table,
                space.cells(),
                self.edge_map.as_ref(),
            )?,
        };
        let t2 = Instant::now();
        let lines = if self.edge_map.is_some() {
            let canvas = LazyCanvas::new(&self.undistort, gray)?;
            self.lines_from(&space, &acc, predicted, &canvas)
        } else {
            let frame = GrayFrame {
                data: gray.data,
                width: w as usize,
                height: h as usize,
            };
            self.lines_from(&space, &acc, predicted, &frame)
        };
        let t3 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(Detection {
            lines: lines.0,
            vanishing_point: lines.1,
            times: StageTimes {
                gray_ms: ms(t0, t1),
                vote_ms: ms(t1, t2),
                segments_ms: ms(t2, t3),
            },
        })
    }

    /// Whether the plumb lines toward the vanishing point `v` (undistorted pixels) are better found
    /// in the transposed frame: some lie beyond [`MAX_PENCIL_BAND_DEG`] of the image vertical and
    /// they lie nearer the horizontal than the vertical over the frame.
    fn portrait(&self, v: &Vector3<f64>) -> bool {
        let (least, most) = pencil_slants(&(self.canvas * v), self.undistort.out_size);
        let limit = MAX_PENCIL_BAND_DEG.to_radians();
        most > limit && std::f64::consts::FRAC_PI_2 - least < most
    }

    /// [`Detector::detect_with`] on the transposed gray frame (`gray_t`, filled by the caller), by
    /// the detector of the transposed camera
    /// (x and y swapped: `fx` with `fy`, `cx` with `cy`, radtan's `p1` with `p2`), the lines
    /// transposed back.
    fn detect_transposed(
        &mut self,
        predicted: Option<Vector3<f64>>,
        rough: Option<Vector3<f64>>,
    ) -> Result<Detection> {
        let swap3 = |v: Vector3<f64>| Vector3::new(v.y, v.x, v.z);
        let swap2 = |v: Vector2<f64>| Vector2::new(v.y, v.x);
        let inner = match &mut self.transposed {
            Some(inner) => inner,
            slot @ None => {
                let camera = transposed_camera(&self.camera)?;
                let engines = (Warper::on(&Backend::Cpu)?, Voter::Cpu);
                let options = self.options.clone();
                slot.insert(Box::new(Detector::build(
                    camera,
                    options,
                    engines,
                    "cpu".into(),
                )?))
            }
        };
        let mut d =
            inner.detect_with(self.gray_t.view(), predicted.map(swap3), rough.map(swap3))?;
        for l in &mut d.lines {
            let [ax, ay, bx, by] = l.raw;
            let s = &mut l.segment;
            let (a, b) = (swap2(s.a), swap2(s.b));
            s.line.n = swap2(s.line.n);
            // Top first, as in the frame's own orientation.
            if a.y <= b.y {
                (s.a, s.b, l.raw) = (a, b, [ay, ax, by, bx]);
            } else {
                (s.a, s.b, l.raw) = (b, a, [by, bx, ay, ax]);
            }
        }
        d.vanishing_point = d.vanishing_point.map(swap3);
        Ok(d)
    }

    /// Peaks -> segments -> consensus -> raw endpoints.
    fn lines_from(
        &self,
        space: &VoteSpace,
        acc: &[u32],
        predicted: Option<Vector3<f64>>,
        frame: &impl GrayRows,
    ) -> (Vec<DetectedLine>, Option<Vector3<f64>>) {
        let o = &self.options;
        // Raw edges vote once a raw row, and a line where undistortion stretches the frame has
        // fewer rows than canvas pixels (the follower then measures its length on the canvas).
        let stretch = self.edge_map.as_ref().map_or(1.0, |m| m.max_stretch);
        let min_votes = (o.min_length_px * o.peak_vote_fraction / stretch).max(2.0) as u32;
        let mut found = peaks(space, acc, min_votes);
        if let VoteSpace::RhoTheta { rho_step, .. } = space {
            let (w, h) = self.undistort.out_size;
            found = drop_ridge_siblings(found, w as f64, h as f64, *rho_step as f64);
        }
        found.truncate(o.max_peaks);
        let so = o.segment_options();
        let segs: Vec<Segment> = found
            .par_iter()
            .flat_map_iter(|p| segments_along_in(frame, &p.line, &so))
            .collect();
        // Canvas -> undistorted pixels (undo the translation).
        let shift = Vector2::new(self.canvas[(0, 2)], self.canvas[(1, 2)]);
        let segs: Vec<Segment> = dedupe(segs, o.search_px)
            .into_iter()
            .map(|s| Segment {
                a: s.a - shift,
                b: s.b - shift,
                line: segments::NormalLine {
                    n: s.line.n,
                    c: s.line.c - s.line.n.dot(&shift),
                },
                ..s
            })
            .collect();
        // The raw frame's left and right borders become edges in the undistorted frame (image beside
        // zero fill): drop segments that run along them.
        let (rw, _) = (self.camera.width as f64, self.camera.height as f64);
        let segs: Vec<Segment> = segs
            .into_iter()
            .filter(|s| {
                self.camera
                    .distort_pixel(&((s.a + s.b) * 0.5))
                    .is_some_and(|m| m.x >= FRAME_BORDER_PX && m.x <= rw - 1.0 - FRAME_BORDER_PX)
            })
            .collect();
        let (vp, plumb) = vanishing_consensus(&segs, &o.agreement(), predicted);
        let lines = segs
            .iter()
            .zip(plumb)
            .filter_map(|(s, is_plumb)| {
                let a = self.camera.distort_pixel(&s.a)?;
                let b = self.camera.distort_pixel(&s.b)?;
                Some(DetectedLine {
                    raw: [a.x, a.y, b.x, b.y],
                    segment: *s,
                    plumb: is_plumb,
                })
            })
            .collect();
        (lines, vp)
    }
}

/// A raw-pixel point of an undistorted-pixel segment at parameter `t` in [0, 1] (for drawing).
pub fn raw_point(camera: &Camera, s: &Segment, t: f64) -> Option<Vector2<f64>> {
    camera.distort_pixel(&(s.a + (s.b - s.a) * t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Distortion;

    #[test]
    fn the_default_shortest_line_shrinks_with_small_frames_only() {
        // (width, height, expected px): 60 from a shorter side of 768 on, in either orientation.
        for (w, h, d) in [
            (4090, 3072, 60.0),
            (1024, 768, 60.0),
            (768, 1024, 60.0),
            (640, 480, 37.5),
            (480, 640, 37.5),
            (512, 384, 30.0),
            (320, 240, 18.75),
            (160, 120, 16.0),
            (1, 1, 16.0),
        ] {
            assert_eq!(default_min_length_px(w, h), d, "{w}x{h}");
            assert_eq!(DetectOptions::for_frame(w, h).min_length_px, d, "{w}x{h}");
        }
        assert_eq!(
            DetectOptions::for_frame(4090, 3072),
            DetectOptions::default()
        );
    }

    #[test]
    fn the_transposed_camera_distorts_the_transposed_pixel() {
        let lenses = [
            Distortion::radtan(&[-0.2, 0.1, 0.003, -0.002, -0.02]).expect("radtan"),
            Distortion::Division { lambda: -0.1 },
            Distortion::Equidistant {
                coefficients: [-0.02, 0.03, -0.01, 0.002],
            },
        ];
        for distortion in lenses {
            let c = Camera::new(640, 480, 600.0, 590.0, 330.0, 235.0, distortion).expect("camera");
            let t = transposed_camera(&c).expect("transposed");
            for (x, y) in [(10.0, 20.0), (600.0, 30.0), (320.0, 470.0), (5.0, 400.0)] {
                let raw = c.distort_pixel(&Vector2::new(x, y)).expect("distort");
                let swapped = t.distort_pixel(&Vector2::new(y, x)).expect("distort");
                assert!(
                    (raw.x - swapped.y).abs() < 1e-9 && (raw.y - swapped.x).abs() < 1e-9,
                    "{distortion:?}: {raw:?} vs {swapped:?}"
                );
            }
        }
    }
}
