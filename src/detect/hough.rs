//! The Hough voting kernel's CPU twin and the vote spaces both twins share.
//!
//! Every edge pixel (see [`super::gradient`]) votes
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

use super::gradient::unpack_gradient;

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

/// The uniform block of `shaders/hough.wgsl` (layout must match).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct HoughParams {
    /// width, height, mode (0: rho-theta, 1: pencil), thetas (rho-theta) or bins (pencil).
    pub size: [u32; 4],
    /// rho-theta: theta_min, theta_step, rho_min, rho_step; pencil: x_min, bin_px, y_ref, 0.
    pub space: [f32; 4],
    /// rho-theta: cx, cy, 0, 0; pencil: the vanishing point x, y, w.
    pub point: [f32; 4],
    /// threshold^2, tan(band + gate), gate, sin(gate).
    pub gate: [f32; 4],
    /// rhos (rho-theta), first row of this band, rows in it, capacity of the edge list.
    pub counts: [u32; 4],
}

impl HoughParams {
    /// The parameters for `space` and `gate` over a `width` x `height` image.
    pub fn new(space: &VoteSpace, gate: &EdgeGate, width: u32, height: u32) -> Self {
        let gates = [
            gate.threshold * gate.threshold,
            (gate.band + gate.gate).min(1.5).tan(),
            gate.gate,
            gate.gate.sin(),
        ];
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
                size: [width, height, 0, *thetas],
                space: [*theta_min, *theta_step, *rho_min, *rho_step],
                point: [centre.0, centre.1, 0.0, 0.0],
                gate: gates,
                counts: [*rhos, 0, height, 0],
            },
            VoteSpace::Pencil {
                vp,
                y_ref,
                x_min,
                bin_px,
                bins,
            } => HoughParams {
                size: [width, height, 1, *bins],
                space: [*x_min, *bin_px, *y_ref, 0.0],
                point: [vp[0], vp[1], vp[2], 0.0],
                gate: gates,
                counts: [0, 0, height, 0],
            },
        }
    }
}

/// Votes of the edge pixel (x, y) with gradient (gx, gy), passed to `vote(cell)`.
#[inline]
pub fn votes_of(
    x: usize,
    y: usize,
    gx: i32,
    gy: i32,
    p: &HoughParams,
    table: &[[f32; 2]],
    mut vote: impl FnMut(usize),
) {
    // Orient the gradient to +x so both edge polarities vote for the same (rho, theta).
    let (gx, gy) = if gx < 0 { (-gx, -gy) } else { (gx, gy) };
    let (gxf, gyf) = (gx as f32, gy as f32);
    let (xf, yf) = (x as f32, y as f32);
    if p.size[2] == 0 {
        let thetas = p.size[3] as i32;
        let angle = gyf.atan2(gxf);
        let lo = ((angle - p.gate[2] - p.space[0]) / p.space[1]).ceil() as i32;
        let hi = ((angle + p.gate[2] - p.space[0]) / p.space[1]).floor() as i32;
        let rhos = p.counts[0] as i32;
        let (dx, dy) = (xf - p.point[0], yf - p.point[1]);
        for t in lo.max(0)..=hi.min(thetas - 1) {
            let [c, s] = table[t as usize];
            let rho = dx * c + dy * s;
            let r = ((rho - p.space[2]) / p.space[3]).floor() as i32;
            if r >= 0 && r < rhos {
                vote(t as usize * rhos as usize + r as usize);
            }
        }
    } else {
        // Direction from the pixel to the vanishing point.
        let dxv = p.point[0] - xf * p.point[2];
        let dyv = p.point[1] - yf * p.point[2];
        let dn = (dxv * dxv + dyv * dyv).sqrt();
        let gn = (gxf * gxf + gyf * gyf).sqrt();
        if (gxf * dxv + gyf * dyv).abs() > gn * dn * p.gate[3] || dyv.abs() < 1e-6 * dn {
            return;
        }
        let x_ref = xf + (p.space[2] - yf) * (dxv / dyv);
        let b = ((x_ref - p.space[0]) / p.space[1]).floor() as i32;
        if b >= 0 && b < p.size[3] as i32 {
            vote(b as usize);
        }
    }
}

/// Fewest edges per parallel task of the CPU vote (each task owns a whole accumulator).
const VOTE_EDGES_PER_TASK: usize = 4096;

/// The CPU twin of the voting kernel: the accumulator (`cells` long) for a list of edge pixels
/// (`[x | y << 16, packed gradient]`, as [`super::gradient::edges_cpu`] and the GPU produce them).
pub fn vote_cpu(edges: &[[u32; 2]], p: &HoughParams, table: &[[f32; 2]], cells: usize) -> Vec<u32> {
    let per_task = VOTE_EDGES_PER_TASK.max(edges.len().div_ceil(2 * rayon::current_num_threads()));
    edges
        .par_chunks(per_task)
        .fold(
            || vec![0u32; cells],
            |mut acc, chunk| {
                for e in chunk {
                    let (x, y) = ((e[0] & 0xffff) as usize, (e[0] >> 16) as usize);
                    let (gx, gy) = unpack_gradient(e[1]);
                    votes_of(x, y, gx, gy, p, table, |c| acc[c] += 1);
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
