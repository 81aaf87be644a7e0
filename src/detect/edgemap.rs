//! Raw edges into the undistorted vote space: a table of the map from raw (distorted) pixels to
//! the detection canvas (undistortion, eq. 11 inverted, then the canvas translation) and of how it
//! turns gradients, on a grid of nodes at most [`EDGE_MAP_STEP_PX`] apart that spans the frame
//! exactly, interpolated bilinearly in f32.
//!
//! With it the edges are found on the raw frame and only their positions and orientations are
//! undistorted, instead of the whole frame (issue 16): the voting kernel (`shaders/hough.wgsl`) and
//! its twin ([`super::hough::vote_cpu_mapped`]) interpolate the same table with the same f32
//! operations.
//!
//! A gradient is a covector: where the map has Jacobian `J` at a raw point, the undistorted image's
//! gradient is `J^-T` times the raw one. Each node holds the canvas position and `J^-T`, both
//! computed in f64 (the Jacobian by central differences of the exact undistortion).
//!
//! Accuracy: each table checks itself at the centres of its cells and is built again with finer
//! nodes where it strays more than [`EDGE_MAP_TARGET_ERROR_PX`] there ([`EdgeMap::new`]); the
//! interpolated position is within [`EDGE_MAP_MAX_ERROR_PX`] of the exact one over the frame for
//! the cameras of the tests (System 1 with division distortion, the strong-barrel test camera,
//! radtan and equidistant imports); tested in `tests/detect.rs`. Votes are binned at
//! 0.5 to 1 px, and the segments themselves are measured on the exactly undistorted frame, so this
//! error only moves votes, never endpoints.

use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::geometry::Camera;

/// Largest spacing of the table's nodes, raw pixels.
pub const EDGE_MAP_STEP_PX: u32 = 8;
/// Largest distance between an interpolated canvas position and the exact one that the tests
/// accept, pixels (a tenth of the finest vote bin, the pencil's 0.5 px).
pub const EDGE_MAP_MAX_ERROR_PX: f64 = 0.05;
/// Largest distance between the interpolated canvas position and the exact one at a cell's
/// centre that a table is built to, pixels (half of [`EDGE_MAP_MAX_ERROR_PX`]: the cells' centres
/// are where interpolation errs most, but between them the map's derivatives vary).
pub const EDGE_MAP_TARGET_ERROR_PX: f64 = 0.5 * EDGE_MAP_MAX_ERROR_PX;
/// Smallest spacing of the nodes, raw pixels (a lens that needs finer is beyond interpolation).
pub const EDGE_MAP_MIN_STEP_PX: f64 = 2.0;
/// Factor on the step the `h^2` law gives, for the error's variation between cells.
const STEP_SAFETY: f64 = 0.9;
/// Step of the central differences that give each node's Jacobian, raw pixels.
const JACOBIAN_STEP_PX: f64 = 0.25;
/// f32 values per node: canvas x, y, then `J^-T` row by row, then two zeros (two `vec4<f32>` on
/// the GPU).
pub const NODE_FLOATS: usize = 8;

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// The raw -> canvas table of one camera and canvas.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeMap {
    /// Nodes along x and y (node (i, j) sits at raw pixel (i / inv_step.0, j / inv_step.1)).
    pub nodes: (u32, u32),
    /// The nodes, row-major, [`NODE_FLOATS`] each.
    pub data: Vec<[f32; NODE_FLOATS]>,
    /// The most canvas pixels one raw row covers along a vertical line, over the nodes (the norm of
    /// the Jacobian's second column; above 1 where undistortion stretches the frame). Raw edges
    /// vote once a raw row, so a line of `D` canvas pixels there has only `D / max_stretch` votes;
    /// detection's peak threshold is lowered by this factor.
    pub max_stretch: f64,
    /// Nodes per raw pixel along x and y (`1 / step`; the step is at most [`EDGE_MAP_STEP_PX`], so
    /// that the nodes span the frame exactly).
    pub inv_step: (f32, f32),
    /// Unique per table, so a GPU detector uploads it once.
    pub id: u64,
}

/// An edge as it votes: canvas position and gradient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MappedEdge {
    /// Canvas position, pixels.
    pub x: f32,
    /// See `x`.
    pub y: f32,
    /// Gradient in the canvas, x.
    pub gx: f32,
    /// Gradient in the canvas, y.
    pub gy: f32,
}

/// The table interpolated at one raw point ([`EdgeMap::at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapAt {
    /// Canvas position, pixels.
    pub x: f32,
    /// See `x`.
    pub y: f32,
    /// `J^-T`, row-major.
    pub inv_t: [f32; 4],
}

impl MapAt {
    /// The first six values of a node (or of nodes interpolated): canvas x, y, then `J^-T`.
    #[inline]
    fn from_values(v: &[f32]) -> Self {
        MapAt {
            x: v[0],
            y: v[1],
            inv_t: [v[2], v[3], v[4], v[5]],
        }
    }

    /// A raw gradient (gx, gy) in the canvas: `J^-T` times it (as `map_gradient` in
    /// `shaders/hough.wgsl`).
    #[inline]
    pub fn gradient(&self, gx: f32, gy: f32) -> (f32, f32) {
        let m = &self.inv_t;
        (m[0] * gx + m[1] * gy, m[2] * gx + m[3] * gy)
    }

    /// A raw edge here with gradient (gx, gy), in the canvas: this position, the gradient through
    /// [`MapAt::gradient`].
    #[inline]
    pub fn edge(&self, gx: f32, gy: f32) -> MappedEdge {
        let (gx, gy) = self.gradient(gx, gy);
        MappedEdge {
            x: self.x,
            y: self.y,
            gx,
            gy,
        }
    }
}

impl EdgeMap {
    /// The table for raw frames of `camera`, onto the canvas `canvas` (undistorted pixel -> canvas
    /// pixel).
    ///
    /// Nodes [`EDGE_MAP_STEP_PX`] apart first; where the interpolated position strays more than
    /// [`EDGE_MAP_TARGET_ERROR_PX`] from the exact one at a cell's centre (where bilinear
    /// interpolation errs most: its error is `h^2/8` times the map's second derivatives), the
    /// table is built again with the step that the `h^2` law gives for the target, at least
    /// [`EDGE_MAP_MIN_STEP_PX`].
    pub fn new(camera: &Camera, canvas: &Matrix3<f64>) -> Result<Self> {
        let first = Self::with_step(camera, canvas, EDGE_MAP_STEP_PX as f64)?;
        let error = first.centre_error(camera, canvas);
        if error <= EDGE_MAP_TARGET_ERROR_PX {
            return Ok(first);
        }
        let step =
            EDGE_MAP_STEP_PX as f64 * (EDGE_MAP_TARGET_ERROR_PX / error).sqrt() * STEP_SAFETY;
        Self::with_step(camera, canvas, step.max(EDGE_MAP_MIN_STEP_PX))
    }

    /// The table with nodes at most `max_step` raw pixels apart, spanning the frame exactly.
    fn with_step(camera: &Camera, canvas: &Matrix3<f64>, max_step: f64) -> Result<Self> {
        // Nodes span the frame exactly, first pixel to last (a lens model need not be defined
        // beyond it).
        let nodes_along = |side: u32| {
            let span = side.saturating_sub(1).max(1) as f64;
            ((span / max_step).ceil() as u32 + 1).max(2)
        };
        let nodes = (nodes_along(camera.width), nodes_along(camera.height));
        let step = |side: u32, n: u32| (side.saturating_sub(1)).max(1) as f64 / (n - 1) as f64;
        let steps = (step(camera.width, nodes.0), step(camera.height, nodes.1));
        let to_canvas = |p: Vector2<f64>| to_canvas(camera, canvas, p);
        let node = |p: Vector2<f64>| -> Result<([f32; NODE_FLOATS], f64)> {
            let bad = || {
                Error::invalid(
                    "camera",
                    format!(
                        "its undistortion is undefined at raw pixel ({}, {})",
                        p.x, p.y
                    ),
                )
            };
            let d = |dx: f64, dy: f64| -> Result<Vector2<f64>> {
                let a = to_canvas(p + Vector2::new(dx, dy)).ok_or_else(bad)?;
                let b = to_canvas(p - Vector2::new(dx, dy)).ok_or_else(bad)?;
                Ok((a - b) / (2.0 * (dx + dy)))
            };
            let (cx, cy) = (d(JACOBIAN_STEP_PX, 0.0)?, d(0.0, JACOBIAN_STEP_PX)?);
            let jac = Matrix2::new(cx.x, cy.x, cx.y, cy.y);
            let c = to_canvas(p).ok_or_else(bad)?;
            let m = jac
                .try_inverse()
                .map(|inv| inv.transpose())
                .ok_or_else(bad)?;
            let values = [
                c.x as f32,
                c.y as f32,
                m[(0, 0)] as f32,
                m[(0, 1)] as f32,
                m[(1, 0)] as f32,
                m[(1, 1)] as f32,
                0.0,
                0.0,
            ];
            Ok((values, cy.norm()))
        };
        // Node rows in parallel (a radtan camera's undistortion iterates: 12 MP takes about 180 ms
        // on one core).
        let rows: Vec<Vec<([f32; NODE_FLOATS], f64)>> = (0..nodes.1)
            .into_par_iter()
            .map(|j| {
                (0..nodes.0)
                    .map(|i| node(Vector2::new(i as f64 * steps.0, j as f64 * steps.1)))
                    .collect::<Result<Vec<_>>>()
            })
            .collect::<Result<_>>()?;
        let nodes_made = rows.concat();
        let max_stretch = nodes_made.iter().map(|n| n.1).fold(1.0, f64::max);
        Ok(EdgeMap {
            nodes,
            data: nodes_made.into_iter().map(|n| n.0).collect(),
            max_stretch,
            inv_step: ((1.0 / steps.0) as f32, (1.0 / steps.1) as f32),
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
        })
    }

    /// The largest distance, over the centres of the cells, between the interpolated canvas
    /// position and the exact one, pixels.
    fn centre_error(&self, camera: &Camera, canvas: &Matrix3<f64>) -> f64 {
        let (nx, ny) = self.nodes;
        let step = (1.0 / self.inv_step.0 as f64, 1.0 / self.inv_step.1 as f64);
        (0..ny - 1)
            .into_par_iter()
            .map(|j| {
                let mut worst = 0.0f64;
                for i in 0..nx - 1 {
                    let p = Vector2::new((i as f64 + 0.5) * step.0, (j as f64 + 0.5) * step.1);
                    let Some(exact) = to_canvas(camera, canvas, p) else {
                        return f64::INFINITY;
                    };
                    let e = self.map(p.x as f32, p.y as f32, 1.0, 0.0);
                    worst = worst.max((Vector2::new(e.x as f64, e.y as f64) - exact).norm());
                }
                worst
            })
            .reduce(|| 0.0, f64::max)
    }

    /// The table at raw point (x, y): its canvas position and `J^-T`, the nodes about it
    /// interpolated bilinearly with the same f32 operations as `map_at` in `shaders/hough.wgsl`.
    #[inline]
    pub fn at(&self, x: f32, y: f32) -> MapAt {
        let (nx, ny) = self.nodes;
        let fx = x * self.inv_step.0;
        let fy = y * self.inv_step.1;
        let i = fx.floor().clamp(0.0, (nx - 2) as f32);
        let j = fy.floor().clamp(0.0, (ny - 2) as f32);
        let (t, s) = (fx - i, fy - j);
        let k = j as usize * nx as usize + i as usize;
        let (a, b) = (&self.data[k], &self.data[k + 1]);
        let (c, d) = (&self.data[k + nx as usize], &self.data[k + nx as usize + 1]);
        let v: [f32; 6] = std::array::from_fn(|q| {
            let top = a[q] + (b[q] - a[q]) * t;
            let bottom = c[q] + (d[q] - c[q]) * t;
            top + (bottom - top) * s
        });
        MapAt::from_values(&v)
    }

    /// The canvas position and gradient of a raw edge at (x, y) with gradient (gx, gy)
    /// ([`EdgeMap::at`], then [`MapAt::edge`]).
    #[inline]
    pub fn map(&self, x: f32, y: f32, gx: f32, gy: f32) -> MappedEdge {
        self.at(x, y).edge(gx, gy)
    }

    /// The largest angle by which the map turns a gradient whose angle from the x axis is within
    /// `half_band` (radians), over the nodes: the raw frame's edge test widens its band by it, so
    /// that no edge within the band in the canvas is lost.
    pub fn band_margin(&self, half_band: f32) -> f32 {
        let angles = [-half_band, 0.0, half_band];
        let mut most = 0.0f32;
        for n in &self.data {
            let node = MapAt::from_values(n);
            for a in angles {
                let (ux, uy) = node.gradient(a.cos(), a.sin());
                let turned = (uy.atan2(ux) - a).abs();
                if turned.is_finite() {
                    most = most.max(turned);
                }
            }
        }
        most
    }
}

/// A raw pixel's canvas position: undistorted exactly, then through `canvas`; `None` where that
/// is not finite.
fn to_canvas(camera: &Camera, canvas: &Matrix3<f64>, p: Vector2<f64>) -> Option<Vector2<f64>> {
    let u = camera.undistort_pixel(&p);
    let q = canvas * Vector3::new(u.x, u.y, 1.0);
    let c = Vector2::new(q.x / q.z, q.y / q.z);
    (c.x.is_finite() && c.y.is_finite()).then_some(c)
}
