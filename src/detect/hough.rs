//! The Hough voting kernel's CPU twin and the vote spaces both twins share.
//!
//! Every edge pixel (see [`super::gradient`]) votes at its sub-pixel position with its five-row
//! orientation
//! * in [`VoteSpace::RhoTheta`] (no calibration): for every theta within `gate` of its gradient angle,
//!   the line `(x - cx) cos(theta) + (y - cy) sin(theta) = rho`, with theta (the normal's angle from +x)
//!   restricted to `band` about 0, i.e. lines within `band` of the image vertical;
//! * in [`VoteSpace::Pencil`] (calibration and reading known): once, for the line joining it to the
//!   predicted vertical vanishing point `v` (undistorted pixels, homogeneous), if its gradient is
//!   within `gate` of perpendicular to that line; the bin is where the line crosses the reference row
//!   `y_ref` (a one-dimensional "angle about v" parameter that also works for `v` at infinity).
//!
//! Arithmetic is f32 as on the GPU; the theta table is computed once on the host and shared.

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use super::edgemap::{EdgeMap, MappedEdge};
use super::gradient::{orientation, unpack_edge, EdgeVote};

/// A vote space.
#[derive(Debug, Clone, PartialEq)]
pub enum VoteSpace {
    /// (rho, theta) lines near the image vertical.
    RhoTheta {
        /// Angle of the first theta bin, radians.
        theta_min: f32,
        /// Theta bin width, radians.
        theta_step: f32,
        /// Number of theta bins.
        thetas: u32,
        /// Rho of the first bin (its lower edge), pixels.
        rho_min: f32,
        /// Rho bin width, pixels.
        rho_step: f32,
        /// Number of rho bins.
        rhos: u32,
        /// Origin of rho (the image centre), pixels.
        centre: (f32, f32),
    },
    /// Lines through one vanishing point.
    Pencil {
        /// Vanishing point (undistorted pixels, homogeneous, unit norm).
        vp: [f32; 3],
        /// Reference row, pixels.
        y_ref: f32,
        /// x of the first bin's lower edge on the reference row, pixels.
        x_min: f32,
        /// Bin width, pixels.
        bin_px: f32,
        /// Number of bins.
        bins: u32,
    },
}

impl VoteSpace {
    /// Number of accumulator cells.
    pub fn cells(&self) -> usize {
        match self {
            VoteSpace::RhoTheta { thetas, rhos, .. } => *thetas as usize * *rhos as usize,
            VoteSpace::Pencil { bins, .. } => *bins as usize,
        }
    }

    /// A (rho, theta) space for a `width` x `height` image.
    pub fn rho_theta(width: u32, height: u32, band: f32, theta_step: f32, rho_step: f32) -> Self {
        let thetas = (2.0 * band / theta_step).round() as u32 + 1;
        let half_diag = 0.5 * ((width as f32).powi(2) + (height as f32).powi(2)).sqrt() + 2.0;
        let rhos = (2.0 * half_diag / rho_step).ceil() as u32;
        VoteSpace::RhoTheta {
            theta_min: -((thetas - 1) as f32) * 0.5 * theta_step,
            theta_step,
            thetas,
            rho_min: -half_diag,
            rho_step,
            rhos,
            centre: ((width as f32 - 1.0) * 0.5, (height as f32 - 1.0) * 0.5),
        }
    }

    /// A pencil through `vp` for a `width` x `height` image: the reference row is the image's middle
    /// row and the bins cover three image widths centred on the image.
    pub fn pencil(width: u32, height: u32, vp: [f64; 3], bin_px: f32) -> Self {
        let n = (vp[0] * vp[0] + vp[1] * vp[1] + vp[2] * vp[2])
            .sqrt()
            .max(f64::MIN_POSITIVE);
        let w = width as f32;
        VoteSpace::Pencil {
            vp: [(vp[0] / n) as f32, (vp[1] / n) as f32, (vp[2] / n) as f32],
            y_ref: (height as f32 - 1.0) * 0.5,
            x_min: -w,
            bin_px,
            bins: (3.0 * w / bin_px).ceil() as u32,
        }
    }

    /// The theta table: `(cos, sin)` of every theta bin centre (empty for a pencil).
    pub fn theta_table(&self) -> Vec<[f32; 2]> {
        match self {
            VoteSpace::RhoTheta {
                theta_min,
                theta_step,
                thetas,
                ..
            } => (0..*thetas)
                .map(|i| {
                    let t = (*theta_min as f64) + i as f64 * (*theta_step as f64);
                    [t.cos() as f32, t.sin() as f32]
                })
                .collect(),
            VoteSpace::Pencil { .. } => Vec::new(),
        }
    }
}

/// Which pixels are edges and how wide the vote is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeGate {
    /// Smallest Sobel magnitude of an edge pixel.
    pub threshold: f32,
    /// Lines within this angle of the image vertical are sought, radians.
    pub band: f32,
    /// Half-width of the vote about the gradient's angle, radians.
    pub gate: f32,
}

/// [`HoughParams::mode`] of a [`VoteSpace::RhoTheta`].
pub const MODE_RHO_THETA: u32 = 0;
/// [`HoughParams::mode`] of a [`VoteSpace::Pencil`].
pub const MODE_PENCIL: u32 = 1;
/// Largest angle, radians, whose tangent bounds the edge test's orientation band (`band + gate`
/// is clamped to it, keeping the tangent finite).
const MAX_BAND_ANGLE: f32 = 1.5;

/// The parameters of both detection kernels and their CPU twins: the uniform block `Params` of
/// `shaders/detect_params.wgsl` (prepended to `shaders/gradient.wgsl` and `shaders/hough.wgsl`),
/// the same fields in the same order. Fields of the mode not in use are 0.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct HoughParams {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// First frame row of the band in flight.
    pub first_row: u32,
    /// Rows in the band in flight.
    pub band_rows: u32,
    /// Entries the band's edge list holds.
    pub edge_capacity: u32,
    /// Smallest squared Sobel magnitude of an edge pixel (`threshold^2`).
    pub threshold2: f32,
    /// `tan(band + gate)`: the largest `|gy| / |gx|` of an edge pixel.
    pub tan_band: f32,
    /// [`MODE_RHO_THETA`] or [`MODE_PENCIL`].
    pub mode: u32,
    /// Half-width of the vote about the gradient's angle, radians.
    pub gate: f32,
    /// `sin(gate)`.
    pub sin_gate: f32,
    /// Rho-theta: number of theta bins.
    pub thetas: u32,
    /// Rho-theta: angle of the first theta bin, radians.
    pub theta_min: f32,
    /// Rho-theta: theta bin width, radians.
    pub theta_step: f32,
    /// Rho-theta: number of rho bins.
    pub rhos: u32,
    /// Rho-theta: rho of the first bin's lower edge, pixels.
    pub rho_min: f32,
    /// Rho-theta: rho bin width, pixels.
    pub rho_step: f32,
    /// Rho-theta: origin of rho, x, pixels.
    pub cx: f32,
    /// Rho-theta: origin of rho, y, pixels.
    pub cy: f32,
    /// Pencil: number of bins along the reference row.
    pub bins: u32,
    /// Pencil: x of the first bin's left edge on the reference row, pixels.
    pub x_min: f32,
    /// Pencil: bin width, pixels.
    pub bin_px: f32,
    /// Pencil: the reference row, pixels.
    pub y_ref: f32,
    /// Pencil: the vanishing point (homogeneous, unit length), x.
    pub vp_x: f32,
    /// Pencil: the vanishing point, y.
    pub vp_y: f32,
    /// Pencil: the vanishing point, w.
    pub vp_w: f32,
    /// The frame row the gradient kernel's gray buffer starts with (set per band).
    pub gray_first_row: u32,
    /// 1 when the edges are raw ones taken into the canvas through an [`EdgeMap`] (bound to the
    /// voting kernel), else 0.
    pub mapped: u32,
    /// The map's nodes along x.
    pub map_nx: u32,
    /// The map's nodes along y.
    pub map_ny: u32,
    /// The map's nodes per raw pixel along x (`1 / step`).
    pub map_inv_step_x: f32,
    /// The map's nodes per raw pixel along y.
    pub map_inv_step_y: f32,
    /// Padding to a multiple of 16 bytes (uniform blocks).
    pad: [u32; 1],
}

impl HoughParams {
    /// These parameters with the edges taken into the canvas through `map` (see
    /// [`vote_cpu_mapped`]).
    pub fn with_map(self, map: &EdgeMap) -> Self {
        HoughParams {
            mapped: 1,
            map_nx: map.nodes.0,
            map_ny: map.nodes.1,
            map_inv_step_x: map.inv_step.0,
            map_inv_step_y: map.inv_step.1,
            ..self
        }
    }

    /// The parameters for `space` and `gate` over a `width` x `height` image (one band: the
    /// whole frame).
    pub fn new(space: &VoteSpace, gate: &EdgeGate, width: u32, height: u32) -> Self {
        let common = HoughParams {
            width,
            height,
            band_rows: height,
            threshold2: gate.threshold * gate.threshold,
            tan_band: (gate.band + gate.gate).min(MAX_BAND_ANGLE).tan(),
            gate: gate.gate,
            sin_gate: gate.gate.sin(),
            ..HoughParams::zeroed()
        };
        match space {
            VoteSpace::RhoTheta {
                theta_min,
                theta_step,
                thetas,
                rho_min,
                rho_step,
                rhos,
                centre,
            } => HoughParams {
                mode: MODE_RHO_THETA,
                thetas: *thetas,
                theta_min: *theta_min,
                theta_step: *theta_step,
                rhos: *rhos,
                rho_min: *rho_min,
                rho_step: *rho_step,
                cx: centre.0,
                cy: centre.1,
                ..common
            },
            VoteSpace::Pencil {
                vp,
                y_ref,
                x_min,
                bin_px,
                bins,
            } => HoughParams {
                mode: MODE_PENCIL,
                bins: *bins,
                x_min: *x_min,
                bin_px: *bin_px,
                y_ref: *y_ref,
                vp_x: vp[0],
                vp_y: vp[1],
                vp_w: vp[2],
                ..common
            },
        }
    }
}

/// Pencil lines whose direction to the vanishing point has a vertical component below this
/// fraction of its length never reach the reference row and do not vote (1e-6 in the shader too).
const PARALLEL_TOLERANCE: f32 = 1e-6;

/// The rho-theta vote of one edge: its sub-pixel position relative to the centre of rho and the
/// theta bins it votes in.
#[derive(Debug, Clone, Copy)]
struct ThetaVote {
    dx: f32,
    dy: f32,
    /// First and last theta bin (inclusive, within the space).
    lo: usize,
    hi: usize,
}

impl ThetaVote {
    /// The vote of edge `e`, or `None` where no theta bin is within the gate.
    #[inline]
    fn of(e: MappedEdge, p: &HoughParams) -> Option<Self> {
        let angle = e.gy.atan2(e.gx);
        let lo = ((angle - p.gate - p.theta_min) / p.theta_step).ceil() as i32;
        let hi = ((angle + p.gate - p.theta_min) / p.theta_step).floor() as i32;
        let (lo, hi) = (lo.max(0), hi.min(p.thetas as i32 - 1));
        (lo <= hi).then_some(ThetaVote {
            dx: e.x - p.cx,
            dy: e.y - p.cy,
            lo: lo as usize,
            hi: hi as usize,
        })
    }

    /// The rho bin of its line at theta bin `t`, if within the space.
    #[inline]
    fn rho_bin(&self, t: usize, p: &HoughParams, table: &[[f32; 2]]) -> Option<usize> {
        let [c, s] = table[t];
        let rho = self.dx * c + self.dy * s;
        let r = ((rho - p.rho_min) / p.rho_step).floor() as i32;
        (r >= 0 && r < p.rhos as i32).then_some(r as usize)
    }
}

/// What edge pixel (x, y) with `v` (its orientation in `gx`, `gy` and its sub-pixel offset) votes
/// with: its sub-pixel position and orientation, taken through `map` into the canvas when the
/// edges are raw ones, its orientation turned to +x so both edge polarities vote for the same
/// line (the same steps as `shaders/hough.wgsl`).
/// With a map, the edge must also pass the edge test's magnitude in the canvas: `sobel`, its 3x3
/// gradient, taken through the map, must reach `threshold2` (squared), else `None`. (Undistortion
/// stretches the frame where it is barrel-distorted, and the raw frame's edges there are stronger
/// than the canvas's.)
#[inline]
pub fn vote_input(
    x: usize,
    y: usize,
    v: EdgeVote,
    sobel: (i32, i32),
    threshold2: f32,
    map: Option<&EdgeMap>,
) -> Option<MappedEdge> {
    let e = MappedEdge {
        x: x as f32 + v.dx(),
        y: y as f32,
        gx: v.gx as f32,
        gy: v.gy as f32,
    };
    let e = match map {
        Some(m) => {
            // The table interpolated once, for both gradients.
            let at = m.at(e.x, e.y);
            let (sx, sy) = at.gradient(sobel.0 as f32, sobel.1 as f32);
            if sx * sx + sy * sy < threshold2 {
                return None;
            }
            at.edge(e.gx, e.gy)
        }
        None => e,
    };
    Some(if e.gx < 0.0 {
        MappedEdge {
            gx: -e.gx,
            gy: -e.gy,
            ..e
        }
    } else {
        e
    })
}

/// Votes of edge `e` ([`vote_input`]), passed to `vote(cell)`.
#[inline]
pub fn votes_of(e: MappedEdge, p: &HoughParams, table: &[[f32; 2]], mut vote: impl FnMut(usize)) {
    if p.mode == MODE_RHO_THETA {
        if let Some(tv) = ThetaVote::of(e, p) {
            let rhos = p.rhos as usize;
            for t in tv.lo..=tv.hi {
                if let Some(r) = tv.rho_bin(t, p, table) {
                    vote(t * rhos + r);
                }
            }
        }
    } else {
        let (gxf, gyf, xf, yf) = (e.gx, e.gy, e.x, e.y);
        // Direction from the pixel to the vanishing point.
        let dxv = p.vp_x - xf * p.vp_w;
        let dyv = p.vp_y - yf * p.vp_w;
        let dn = (dxv * dxv + dyv * dyv).sqrt();
        let gn = (gxf * gxf + gyf * gyf).sqrt();
        if (gxf * dxv + gyf * dyv).abs() > gn * dn * p.sin_gate
            || dyv.abs() < PARALLEL_TOLERANCE * dn
        {
            return;
        }
        let x_ref = xf + (p.y_ref - yf) * (dxv / dyv);
        let b = ((x_ref - p.x_min) / p.bin_px).floor() as i32;
        if b >= 0 && b < p.bins as i32 {
            vote(b as usize);
        }
    }
}

/// Theta bins (accumulator rows) per parallel task of the CPU rho-theta vote: each task owns its
/// rows of the one accumulator (a few hundred kilobytes, cache-resident) and takes the votes of
/// the edges whose theta range meets them.
const VOTE_THETAS_PER_TASK: usize = 16;

/// Fewest edges per parallel task of the CPU pencil vote (each task owns a whole accumulator).
const VOTE_EDGES_PER_TASK: usize = 4096;

/// The CPU twin of the voting kernel: the accumulator (`cells` long) for a list of edge pixels
/// (`[x | y << 16, packed word]`, as [`super::gradient::edges_cpu`] and the GPU produce them) of
/// the `p.width` x `p.height` frame `gray`, each voting with its five-row orientation
/// ([`orientation`]).
///
/// In the rho-theta space the accumulator (megabytes) is not copied per thread: the edges' votes are
/// prepared once, then each task fills its own 16 theta rows of the one accumulator from the edges
/// whose theta range meets them. The pencil space (one row) is summed from per-task copies.
pub fn vote_cpu(
    edges: &[[u32; 2]],
    gray: &[u8],
    p: &HoughParams,
    table: &[[f32; 2]],
    cells: usize,
) -> Vec<u32> {
    vote_cpu_mapped(edges, gray, p, table, cells, None)
}

/// [`vote_cpu`] for edges of a raw (distorted) frame `gray`, whose positions and orientations
/// `map` takes into the vote space's canvas ([`EdgeMap`]); `None` is [`vote_cpu`].
pub fn vote_cpu_mapped(
    edges: &[[u32; 2]],
    gray: &[u8],
    p: &HoughParams,
    table: &[[f32; 2]],
    cells: usize,
    map: Option<&EdgeMap>,
) -> Vec<u32> {
    let dims = (p.width as usize, p.height as usize);
    let vote_of = |e: &[u32; 2]| {
        let (x, y) = ((e[0] & 0xffff) as usize, (e[0] >> 16) as usize);
        let (gx, gy) = orientation(gray, dims, (x, y));
        let word = unpack_edge(e[1]);
        let v = EdgeVote { gx, gy, ..word };
        vote_input(x, y, v, (word.gx, word.gy), p.threshold2, map)
    };
    if p.mode == MODE_RHO_THETA {
        let rhos = p.rhos as usize;
        let mut acc = vec![0u32; cells];
        if rhos == 0 || cells < p.thetas as usize * rhos {
            return acc;
        }
        let votes: Vec<ThetaVote> = edges
            .par_iter()
            .filter_map(|e| vote_of(e).and_then(|v| ThetaVote::of(v, p)))
            .collect();
        // Each task's edges: those whose theta range meets its rows.
        let tasks = (p.thetas as usize).div_ceil(VOTE_THETAS_PER_TASK);
        let mut by_task: Vec<Vec<u32>> = vec![Vec::new(); tasks];
        for (i, v) in votes.iter().enumerate() {
            for list in &mut by_task[v.lo / VOTE_THETAS_PER_TASK..=v.hi / VOTE_THETAS_PER_TASK] {
                list.push(i as u32);
            }
        }
        acc[..p.thetas as usize * rhos]
            .par_chunks_mut(rhos * VOTE_THETAS_PER_TASK)
            .zip(&by_task)
            .enumerate()
            .for_each(|(k, (rows, list))| {
                let t0 = k * VOTE_THETAS_PER_TASK;
                let t1 = t0 + rows.len() / rhos;
                for &i in list {
                    let v = &votes[i as usize];
                    for t in v.lo.max(t0)..=v.hi.min(t1 - 1) {
                        if let Some(r) = v.rho_bin(t, p, table) {
                            rows[(t - t0) * rhos + r] += 1;
                        }
                    }
                }
            });
        return acc;
    }
    let per_task = VOTE_EDGES_PER_TASK.max(edges.len().div_ceil(2 * rayon::current_num_threads()));
    edges
        .par_chunks(per_task)
        .fold(
            || vec![0u32; cells],
            |mut acc, chunk| {
                for e in chunk {
                    if let Some(v) = vote_of(e) {
                        votes_of(v, p, table, |c| acc[c] += 1);
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![0u32; cells],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        )
}
