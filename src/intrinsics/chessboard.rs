//! Chessboard inner-corner detection with sub-pixel refinement.
//!
//! 0. Scale: the steps below run at a search scale that sizes their filters, first the frame's,
//!    then halved while no board is found or the board's squares are small for it (under scale 1
//!    on the frame enlarged), so that boards small in their frame and small frames are found.
//! 1. Saddle response `Ixy^2 - Ixx Iyy` of the Hessian of the Gaussian-blurred image (positive only at
//!    saddle points, which the inner corners of a chessboard are), non-maximum suppression.
//! 2. Grid growing from the strongest candidates: a seed and its two nearest roughly perpendicular
//!    neighbours give the first cells; every unknown neighbouring cell is predicted by a local affine
//!    fit of the known cells around it (which follows perspective) and takes the nearest candidate
//!    within a third of the local spacing. A board is found when the grown grid is exactly the board's
//!    `cols x rows`.
//! 3. Labelling: `i` runs along the board's `cols` side, `j` along `rows`, with a fixed handedness
//!    (`(p(1,0) - p(0,0)) x (p(0,1) - p(0,0)) > 0` in pixels), so every view's board frame is a proper
//!    rotation of the others' (a 180-degree relabelling remains possible and is harmless).
//! 4. Sub-pixel refinement: the point where the image gradients in a window are orthogonal to the
//!    directions from it (the classic saddle refinement), iterated.

use std::collections::{HashMap, VecDeque};

use nalgebra::{Matrix2, Vector2};

use crate::filter::gaussian_blur;
use crate::image::Image;

/// Found board corners: `cols * rows` pixel positions, row-major (`j * cols + i`).
#[derive(Debug, Clone, PartialEq)]
pub struct BoardCorners {
    /// Inner corners along the board's first side.
    pub cols: usize,
    /// Inner corners along its second side.
    pub rows: usize,
    /// Corner positions, pixels (OpenCV's centre-of-pixel convention).
    pub points: Vec<Vector2<f64>>,
    /// A full row or column of corners as strong as the board's found just beyond it, as the
    /// board size one larger along a side (`(cols + 1, rows)` or `(cols, rows + 1)`): the photo
    /// may show a larger board than was asked for.
    pub larger: Option<(usize, usize)>,
}

/// Least strength, as a share of the board's median corner, of the corners of a row or column
/// beyond the board for it to count as more board (a border's or clutter's are weaker or missing).
const LARGER_BOARD_STRENGTH: f64 = 0.25;

/// Strongest candidates tried as seeds.
const SEEDS: usize = 40;
/// Most candidates kept after non-maximum suppression.
const MAX_CANDIDATES: usize = 600;
/// Candidates weaker than this share of the strongest are dropped.
const RESPONSE_FRACTION: f64 = 0.02;
/// A predicted cell takes the nearest candidate within this share of the local spacing.
const MATCH_FRACTION: f64 = 0.33;
/// Least strength, as a share of the median of the corners grown so far, of a candidate a cell
/// takes: a board's corners are saddles of one contrast, give or take blur and foreshortening,
/// while the weak saddles of clutter and of a square's texture are tens of times fainter (one
/// taken where the prediction fell between corners put a corner 24 px astray, exit 0).
const GROW_STRENGTH_FRACTION: f64 = 0.1;
/// Largest bend of a found board's rows and columns ([`largest_bend`]): the real views'
/// (strong barrel distortion and perspective among them) bend at most 0.15, a corner taken half a
/// cell astray 0.6 or more; a board bent further is not taken (the next seed is tried).
const MAX_BEND: f64 = 0.35;
/// Half-size of the sub-pixel window, pixels (scaled with the image).
const SUBPIX_HALF: f64 = 5.0;
/// Sub-pixel iterations.
const SUBPIX_ITERATIONS: usize = 20;

fn gray_f64(img: &Image) -> (Vec<f64>, usize, usize) {
    let g = crate::detect::to_gray8(img);
    (
        g.data.iter().map(|&v| v as f64).collect(),
        g.width as usize,
        g.height as usize,
    )
}

/// A blurred copy of a plane.
fn blur(src: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    let mut out = src.to_vec();
    gaussian_blur(&mut out, w, h, sigma);
    out
}

/// Saddle candidates (position, response), strongest first.
fn candidates(img: &[f64], w: usize, h: usize, sigma: f64) -> Vec<(Vector2<f64>, f64)> {
    let b = blur(img, w, h, sigma);
    let at = |x: usize, y: usize| b[y * w + x];
    let mut resp = vec![0.0f64; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let ixx = at(x + 1, y) - 2.0 * at(x, y) + at(x - 1, y);
            let iyy = at(x, y + 1) - 2.0 * at(x, y) + at(x, y - 1);
            let ixy =
                0.25 * (at(x + 1, y + 1) - at(x + 1, y - 1) - at(x - 1, y + 1) + at(x - 1, y - 1));
            resp[y * w + x] = (ixy * ixy - ixx * iyy).max(0.0);
        }
    }
    let max = resp.iter().copied().fold(0.0, f64::max);
    let nms = (2.0 * sigma).ceil() as usize + 1;
    let mut out = Vec::new();
    for y in nms..h.saturating_sub(nms) {
        for x in nms..w.saturating_sub(nms) {
            let v = resp[y * w + x];
            if v <= RESPONSE_FRACTION * max {
                continue;
            }
            let mut best = true;
            'n: for yy in y - nms..=y + nms {
                for xx in x - nms..=x + nms {
                    let u = resp[yy * w + xx];
                    if u > v || (u == v && (yy, xx) < (y, x)) {
                        best = false;
                        break 'n;
                    }
                }
            }
            if best {
                out.push((Vector2::new(x as f64, y as f64), v));
            }
        }
    }
    out.sort_by(|a, b| b.1.total_cmp(&a.1));
    out.truncate(MAX_CANDIDATES);
    out
}

/// Samples on the ring of the X-corner test.
const RING_SAMPLES: usize = 32;
/// Smallest contrast on the ring, gray levels: a few times a JPEG's noise, so that a board lit
/// dimly or seen through haze (black and white 20 levels apart) is still found (at 20 levels here
/// no view of such a board was, where OpenCV finds all).
const RING_CONTRAST: f64 = 8.0;

/// Whether `p` looks like an X-corner: on a ring around it the image alternates dark and light
/// exactly four times (a board's outer T-junctions and other clutter give two or more).
fn is_x_corner(img: &[f64], w: usize, h: usize, p: Vector2<f64>, radius: f64) -> bool {
    let vals: Vec<f64> = (0..RING_SAMPLES)
        .map(|k| {
            let a = k as f64 / RING_SAMPLES as f64 * std::f64::consts::TAU;
            let x = (p.x + radius * a.cos()).round().clamp(0.0, w as f64 - 1.0) as usize;
            let y = (p.y + radius * a.sin()).round().clamp(0.0, h as f64 - 1.0) as usize;
            img[y * w + x]
        })
        .collect();
    let (lo, hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| {
            (a.0.min(*v), a.1.max(*v))
        });
    if hi - lo < RING_CONTRAST {
        return false;
    }
    let mid = 0.5 * (lo + hi);
    let changes = (0..RING_SAMPLES)
        .filter(|&k| (vals[k] > mid) != (vals[(k + 1) % RING_SAMPLES] > mid))
        .count();
    changes == 4
}

/// Affine fit (i, j) -> pixel over known cells near `target`; the predicted position and the local
/// spacing.
fn predict(
    grid: &HashMap<(i32, i32), Vector2<f64>>,
    target: (i32, i32),
) -> Option<(Vector2<f64>, f64)> {
    let mut rows = Vec::new();
    for r in 1..=3 {
        rows.clear();
        for di in -r..=r {
            for dj in -r..=r {
                if let Some(p) = grid.get(&(target.0 + di, target.1 + dj)) {
                    rows.push(((target.0 + di) as f64, (target.1 + dj) as f64, *p));
                }
            }
        }
        if rows.len() >= 3 {
            // Least squares p = A [i, j, 1].
            let mut m = nalgebra::Matrix3::<f64>::zeros();
            let mut bx = nalgebra::Vector3::<f64>::zeros();
            let mut by = nalgebra::Vector3::<f64>::zeros();
            for (i, j, p) in &rows {
                let v = nalgebra::Vector3::new(*i, *j, 1.0);
                m += v * v.transpose();
                bx += v * p.x;
                by += v * p.y;
            }
            if let Some(inv) = m.try_inverse() {
                let (ax, ay) = (inv * bx, inv * by);
                let q = nalgebra::Vector3::new(target.0 as f64, target.1 as f64, 1.0);
                let step = (Vector2::new(ax.x, ay.x).norm()).min(Vector2::new(ax.y, ay.y).norm());
                if step.is_finite() && step > 0.0 {
                    return Some((Vector2::new(ax.dot(&q), ay.dot(&q)), step));
                }
            }
        }
    }
    None
}

/// Grows a grid from seed candidate `s`; returns cell -> candidate index.
fn grow(cands: &[(Vector2<f64>, f64)], s: usize) -> Option<HashMap<(i32, i32), usize>> {
    let p0 = cands[s].0;
    // The seed's neighbours are corners of its own strength, as every cell's are below.
    let seed_floor = GROW_STRENGTH_FRACTION * cands[s].1;
    let mut near: Vec<(f64, usize)> = cands
        .iter()
        .enumerate()
        .filter(|(i, c)| *i != s && c.1 >= seed_floor)
        .map(|(i, c)| ((c.0 - p0).norm(), i))
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (d1, n1) = *near.first()?;
    let u = (cands[n1].0 - p0) / d1;
    let (_, n2) = *near.iter().skip(1).take(8).find(|(d, i)| {
        let v = (cands[*i].0 - p0) / *d;
        u.dot(&v).abs() < 0.5 && *d < 2.0 * d1
    })?;
    let mut cell_of: HashMap<(i32, i32), usize> = HashMap::new();
    let mut pos: HashMap<(i32, i32), Vector2<f64>> = HashMap::new();
    let mut used = vec![false; cands.len()];
    for (cell, i) in [((0, 0), s), ((1, 0), n1), ((0, 1), n2)] {
        cell_of.insert(cell, i);
        pos.insert(cell, cands[i].0);
        used[i] = true;
    }
    let mut strengths: Vec<f64> = [s, n1, n2].iter().map(|&i| cands[i].1).collect();
    let mut queue: VecDeque<(i32, i32)> = VecDeque::from([(0, 0), (1, 0), (0, 1)]);
    while let Some((i, j)) = queue.pop_front() {
        strengths.sort_by(f64::total_cmp);
        let floor = GROW_STRENGTH_FRACTION * strengths[strengths.len() / 2];
        for t in [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)] {
            if pos.contains_key(&t) || pos.len() > 400 {
                continue;
            }
            let Some((q, step)) = predict(&pos, t) else {
                continue;
            };
            let best = cands
                .iter()
                .enumerate()
                .filter(|(k, c)| !used[*k] && c.1 >= floor)
                .map(|(k, c)| ((c.0 - q).norm(), k))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((d, k)) = best {
                if d <= MATCH_FRACTION * step {
                    used[k] = true;
                    strengths.push(cands[k].1);
                    cell_of.insert(t, k);
                    pos.insert(t, cands[k].0);
                    queue.push_back(t);
                }
            }
        }
    }
    Some(cell_of)
}

/// Sub-pixel saddle refinement of `p` on the (lightly blurred) image.
fn refine(img: &[f64], w: usize, h: usize, p: Vector2<f64>, half: f64) -> Vector2<f64> {
    let at = |x: i64, y: i64| {
        img[(y.clamp(0, h as i64 - 1) as usize) * w + x.clamp(0, w as i64 - 1) as usize]
    };
    let r = half.ceil() as i64;
    let mut q = p;
    for _ in 0..SUBPIX_ITERATIONS {
        let (cx, cy) = (q.x.round() as i64, q.y.round() as i64);
        let mut a = Matrix2::zeros();
        let mut b = Vector2::zeros();
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                let g = Vector2::new(
                    0.5 * (at(x + 1, y) - at(x - 1, y)),
                    0.5 * (at(x, y + 1) - at(x, y - 1)),
                );
                let d = Vector2::new(x as f64, y as f64) - q;
                let wgt = (-(d.norm_squared()) / (half * half)).exp();
                let gg = g * g.transpose() * wgt;
                a += gg;
                b += gg * Vector2::new(x as f64, y as f64);
            }
        }
        let Some(inv) = a.try_inverse() else { break };
        let next = inv * b;
        if !next.iter().all(|v| v.is_finite()) || (next - p).norm() > 2.0 * half {
            break;
        }
        let moved = (next - q).norm();
        q = next;
        if moved < 1e-3 {
            break;
        }
    }
    q
}

/// How far the corners of a board (`points`, row-major) stray from straight, evenly spaced rows
/// and columns: the largest second difference `|p(k-1) - 2 p(k) + p(k+1)|` along a row or column,
/// as a share of the half-span `|p(k+1) - p(k-1)| / 2` there. Perspective and lens distortion
/// bend a board's lines smoothly (a few per cent); a corner out of place bends them sharply.
/// Infinite where `points` holds fewer than `cols * rows` corners.
pub fn largest_bend(points: &[Vector2<f64>], cols: usize, rows: usize) -> f64 {
    if points.len() < cols.saturating_mul(rows) {
        return f64::INFINITY;
    }
    let at = |a: usize, b: usize| points[b * cols + a];
    let bend = |p: Vector2<f64>, q: Vector2<f64>, r: Vector2<f64>| {
        (p - 2.0 * q + r).norm() / (0.5 * (r - p).norm()).max(f64::MIN_POSITIVE)
    };
    let mut worst: f64 = 0.0;
    for b in 0..rows {
        for a in 1..cols.saturating_sub(1) {
            worst = worst.max(bend(at(a - 1, b), at(a, b), at(a + 1, b)));
        }
    }
    for a in 0..cols {
        for b in 1..rows.saturating_sub(1) {
            worst = worst.max(bend(at(a, b - 1), at(a, b), at(a, b + 1)));
        }
    }
    worst
}

/// Least difference, as a share of the contrast between neighbouring squares of the board's edge
/// row, between a square of that row and the square beyond it for the board to go on there
/// ([`checker_continues`]).
const CHECKER_CONTRAST_FRACTION: f64 = 0.5;

/// How far from a row of corners, as a share of the spacing across it, the squares on either
/// side are sampled ([`checker_continues`]): a quarter, so that the half-width squares some
/// boards are printed with at their edges are still sampled inside.
const BEYOND_SAMPLE: f64 = 0.25;

/// Whether the squares beyond a row of corners `outer` (found just outside a board, next to the
/// board's edge row `inner`, corner for corner) continue the board's checker: each square beyond
/// the row differs from the board's square inside it by at least [`CHECKER_CONTRAST_FRACTION`] of
/// the contrast between neighbouring inside squares, in alternating sign. Beyond a board's border
/// lies its margin, alike for every square. Squares are sampled at their centres in `img`.
fn checker_continues(
    img: &[f64],
    w: usize,
    h: usize,
    outer: &[Vector2<f64>],
    inner: &[Vector2<f64>],
) -> bool {
    let at = |p: Vector2<f64>| {
        let x = p.x.clamp(0.0, (w - 1) as f64);
        let y = p.y.clamp(0.0, (h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let top = img[y0 * w + x0] + fx * (img[y0 * w + x1] - img[y0 * w + x0]);
        let bottom = img[y1 * w + x0] + fx * (img[y1 * w + x1] - img[y1 * w + x0]);
        top + fy * (bottom - top)
    };
    // For each pair of neighbouring corners: the square inside the row and the one beyond it.
    let pairs: Vec<(f64, f64)> = (1..outer.len().min(inner.len()))
        .map(|k| {
            let mid = 0.5 * (outer[k - 1] + outer[k]);
            let out = BEYOND_SAMPLE * 0.5 * ((outer[k - 1] - inner[k - 1]) + (outer[k] - inner[k]));
            (at(mid - out), at(mid + out))
        })
        .collect();
    let mut contrast: Vec<f64> = pairs.windows(2).map(|p| (p[1].0 - p[0].0).abs()).collect();
    contrast.sort_by(f64::total_cmp);
    let Some(&reference) = contrast.get(contrast.len() / 2) else {
        return false;
    };
    let steps: Vec<f64> = pairs
        .iter()
        .map(|(inside, beyond)| beyond - inside)
        .collect();
    steps
        .iter()
        .all(|d| d.abs() >= CHECKER_CONTRAST_FRACTION * reference)
        && steps.windows(2).all(|d| d[0] * d[1] < 0.0)
}

/// Image side, pixels, searched at scale 1 first: the filters' and the X-corner test's sizes are
/// scaled with the image's shorter side over this ([`find_chessboard`]).
pub const UNIT_SCALE_SIDE: f64 = 480.0;
/// Smallest scale searched: boards whose squares are about 5 px.
pub const MIN_SCALE: f64 = 0.25;
/// A board found at scale `s` whose neighbouring corners lie closer than this many times `s`
/// (pixels; the spacing a tenth of the board's neighbouring corners fall short of) is searched
/// again at half the scale: at scale 1 the X-corner test's ring (radius 5 px) reaches past a
/// square of under 10 px into a board's margin and frame, so the board's border passes for one
/// more row of corners, and the filters blur small squares.
pub const SPACING_PER_SCALE: f64 = 20.0;
/// Below scale 1 the image is searched enlarged (bilinear, by an integer factor up to this) at
/// scale 1 or more: the filters and the ring test are too coarse under 2 px.
const MAX_ENLARGEMENT: usize = 4;
/// Largest enlarged image searched, pixels.
const MAX_ENLARGED_PIXELS: usize = 8_000_000;

/// Finds a `cols x rows` inner-corner chessboard in `img`; `None` if it is not fully visible.
///
/// The image is searched at scales from its own (shorter side / [`UNIT_SCALE_SIDE`]) down by
/// halves to [`MIN_SCALE`], so that small boards in large frames and boards of small frames are
/// found; a board whose squares are small for the scale it was found at
/// ([`SPACING_PER_SCALE`]) is searched for again at the next, and the finer find is kept. Scales
/// under 1 search the image enlarged; corners are given in the image's own pixels.
pub fn find_chessboard(img: &Image, cols: usize, rows: usize) -> Option<BoardCorners> {
    let (g, w, h) = gray_f64(img);
    if w < 16 || h < 16 {
        return None;
    }
    let base = w.min(h) as f64 / UNIT_SCALE_SIDE;
    let mut scales = Vec::new();
    let mut s = base.max(MIN_SCALE);
    while s >= MIN_SCALE {
        scales.push(s);
        // From above 1 the ladder steps onto 1 itself, searched without enlarging.
        s = if s > 1.0 && s < 2.0 { 1.0 } else { s / 2.0 };
    }
    let mut found: Option<BoardCorners> = None;
    for s in scales {
        let k = if s >= 1.0 {
            1
        } else {
            (1.0 / s).ceil() as usize
        };
        if k > 1 && (k > MAX_ENLARGEMENT || w * h * k * k > MAX_ENLARGED_PIXELS) {
            break;
        }
        let board = if k == 1 {
            find_at(&g, w, h, cols, rows, s)
        } else {
            let (big, bw, bh) = enlarge(&g, w, h, k);
            find_at(&big, bw, bh, cols, rows, s * k as f64).map(|mut b| {
                // Pixel centres at integers in both: x = (X + 0.5) / k - 0.5.
                for p in &mut b.points {
                    *p = (*p + Vector2::repeat(0.5)) / k as f64 - Vector2::repeat(0.5);
                }
                b
            })
        };
        match board {
            Some(b) => {
                let fine = close_spacing(&b.points, cols, rows) >= SPACING_PER_SCALE * s;
                found = Some(b);
                if fine {
                    break;
                }
            }
            // A board found at a coarser scale stands where the finer search finds none.
            None if found.is_some() => break,
            None => {}
        }
    }
    found
}

/// The plane `g` (`w x h`) enlarged `k` times by bilinear interpolation, pixel centres kept
/// (output pixel `X` samples `(X + 0.5) / k - 0.5`, clamped to the edge).
fn enlarge(g: &[f64], w: usize, h: usize, k: usize) -> (Vec<f64>, usize, usize) {
    let (bw, bh) = (w * k, h * k);
    let taps = |n: usize, m: usize| -> Vec<(usize, usize, f64)> {
        (0..n * k)
            .map(|x| {
                let u = ((x as f64 + 0.5) / k as f64 - 0.5).clamp(0.0, (m - 1) as f64);
                let i = (u.floor() as usize).min(m - 1);
                (i, (i + 1).min(m - 1), u - i as f64)
            })
            .collect()
    };
    let (xs, ys) = (taps(w, w), taps(h, h));
    let mut out = Vec::with_capacity(bw * bh);
    for &(y0, y1, fy) in &ys {
        let (r0, r1) = (&g[y0 * w..(y0 + 1) * w], &g[y1 * w..(y1 + 1) * w]);
        out.extend(xs.iter().map(|&(x0, x1, fx)| {
            let top = r0[x0] + fx * (r0[x1] - r0[x0]);
            let bottom = r1[x0] + fx * (r1[x1] - r1[x0]);
            top + fy * (bottom - top)
        }));
    }
    (out, bw, bh)
}

/// The distance between neighbouring corners along the rows and columns of a board (`points`,
/// row-major) that a tenth of them fall short of: where the board is foreshortened, the far end's
/// squares set the scale it needs.
fn close_spacing(points: &[Vector2<f64>], cols: usize, rows: usize) -> f64 {
    let at = |a: usize, b: usize| points[b * cols + a];
    let mut d: Vec<f64> = (0..rows)
        .flat_map(|b| (1..cols).map(move |a| (at(a, b) - at(a - 1, b)).norm()))
        .chain((1..rows).flat_map(|b| (0..cols).map(move |a| (at(a, b) - at(a, b - 1)).norm())))
        .collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 10).copied().unwrap_or(0.0)
}

/// Whether a row along `i` and a column along `j` just outside the window `(imin, jmin, ni, nj)`
/// of the grown grid `cells` are more board: every corner strong and the squares beyond it
/// continuing the board's checker in `light` (the plane `w x h` the X-corner test reads).
fn more_board_beyond(
    cells: &HashMap<(i32, i32), usize>,
    cands: &[(Vector2<f64>, f64)],
    (light, w, h): (&[f64], usize, usize),
    (imin, jmin, ni, nj): (i32, i32, i32, i32),
) -> (bool, bool) {
    let mut strengths: Vec<f64> = (0..ni)
        .flat_map(|di| (0..nj).map(move |dj| (imin + di, jmin + dj)))
        .filter_map(|c| cells.get(&c).map(|&k| cands[k].1))
        .collect();
    strengths.sort_by(f64::total_cmp);
    let floor = LARGER_BOARD_STRENGTH * strengths.get(strengths.len() / 2).copied().unwrap_or(0.0);
    let strong = |c: (i32, i32)| cells.get(&c).is_some_and(|&k| cands[k].1 >= floor);
    // A row (along i) or column (along j) just outside the window, every corner strong and
    // the squares beyond it continuing the board's checker (a board's own border, the
    // margin's edge against a frame or a table, gives a row of saddles as strong as a
    // board's weaker corners, but uniform paper beyond them).
    let line = |cs: Vec<(i32, i32)>| -> Option<Vec<Vector2<f64>>> {
        cs.iter()
            .map(|c| cells.get(c).map(|&k| cands[k].0))
            .collect()
    };
    let more_board = |outer: Vec<(i32, i32)>, inner: Vec<(i32, i32)>| {
        outer.iter().all(|&c| strong(c))
            && line(outer)
                .zip(line(inner))
                .is_some_and(|(o, i)| checker_continues(light, w, h, &o, &i))
    };
    let beyond_i = [(imin - 1, imin), (imin + ni, imin + ni - 1)]
        .iter()
        .any(|&(i, at)| {
            more_board(
                (0..nj).map(|dj| (i, jmin + dj)).collect(),
                (0..nj).map(|dj| (at, jmin + dj)).collect(),
            )
        });
    let beyond_j = [(jmin - 1, jmin), (jmin + nj, jmin + nj - 1)]
        .iter()
        .any(|&(j, at)| {
            more_board(
                (0..ni).map(|di| (imin + di, j)).collect(),
                (0..ni).map(|di| (imin + di, at)).collect(),
            )
        });
    (beyond_i, beyond_j)
}

/// [`find_chessboard`] in the plane `g` at one scale.
fn find_at(
    g: &[f64],
    w: usize,
    h: usize,
    cols: usize,
    rows: usize,
    scale: f64,
) -> Option<BoardCorners> {
    let light = blur(g, w, h, 0.7 * scale);
    let cands: Vec<(Vector2<f64>, f64)> = candidates(g, w, h, 1.5 * scale)
        .into_iter()
        .filter(|c| {
            [3.0, 5.0]
                .iter()
                .any(|r| is_x_corner(&light, w, h, c.0, r * scale))
        })
        .collect();
    if cands.len() < cols * rows {
        return None;
    }
    for s in 0..SEEDS.min(cands.len()) {
        let Some(cells) = grow(&cands, s) else {
            continue;
        };
        if cells.len() < cols * rows {
            continue;
        }
        // The fully populated cols x rows (or rows x cols) window of the grown grid with the strongest
        // corners: growth may run a row or two past the board onto its border or clutter.
        let (gi0, gi1) = cells
            .keys()
            .fold((i32::MAX, i32::MIN), |a, c| (a.0.min(c.0), a.1.max(c.0)));
        let (gj0, gj1) = cells
            .keys()
            .fold((i32::MAX, i32::MIN), |a, c| (a.0.min(c.1), a.1.max(c.1)));
        let mut best: Option<(f64, i32, i32, bool)> = None;
        for transpose in [false, true] {
            let (ni, nj) = if transpose {
                (rows, cols)
            } else {
                (cols, rows)
            };
            let (ni, nj) = (ni as i32, nj as i32);
            for i0 in gi0..=gi1 - ni + 1 {
                for j0 in gj0..=gj1 - nj + 1 {
                    let mut total = 0.0;
                    let mut full = true;
                    'w: for di in 0..ni {
                        for dj in 0..nj {
                            match cells.get(&(i0 + di, j0 + dj)) {
                                Some(&k) => total += cands[k].1,
                                None => {
                                    full = false;
                                    break 'w;
                                }
                            }
                        }
                    }
                    if full && best.is_none_or(|b| total > b.0) {
                        best = Some((total, i0, j0, transpose));
                    }
                }
            }
        }
        let Some((_, imin, jmin, transpose)) = best else {
            continue;
        };
        let (ni, nj) = if transpose {
            (rows, cols)
        } else {
            (cols, rows)
        };
        let (beyond_i, beyond_j) = more_board_beyond(
            &cells,
            &cands,
            (&light, w, h),
            (imin, jmin, ni as i32, nj as i32),
        );
        let larger = match (beyond_i, beyond_j) {
            (false, false) => None,
            // i runs along `cols` unless transposed.
            (true, _) if !transpose => Some((cols + 1, rows)),
            (true, _) => Some((cols, rows + 1)),
            (false, true) if !transpose => Some((cols, rows + 1)),
            (false, true) => Some((cols + 1, rows)),
        };
        // Cell (a, b) with a along `cols`.
        let get = |a: usize, b: usize| -> Option<Vector2<f64>> {
            let key = if transpose {
                (imin + b as i32, jmin + a as i32)
            } else {
                (imin + a as i32, jmin + b as i32)
            };
            cells.get(&key).map(|&k| cands[k].0)
        };
        let mut pts = Vec::with_capacity(cols * rows);
        for b in 0..rows {
            for a in 0..cols {
                pts.push(get(a, b)?);
            }
        }
        // Fixed handedness: flip the second axis if needed.
        let e1 = pts[1] - pts[0];
        let e2 = pts[cols] - pts[0];
        if e1.x * e2.y - e1.y * e2.x < 0.0 {
            let mut flipped = Vec::with_capacity(pts.len());
            for b in (0..rows).rev() {
                flipped.extend_from_slice(&pts[b * cols..(b + 1) * cols]);
            }
            pts = flipped;
        }
        if largest_bend(&pts, cols, rows) > MAX_BEND {
            continue;
        }
        // Each corner's window stays inside its own squares: under strong perspective the far rows are
        // only a few pixels apart.
        let points = pts
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let nearest = pts
                    .iter()
                    .enumerate()
                    .filter(|(m, _)| *m != k)
                    .map(|(_, q)| (q - p).norm())
                    .fold(f64::INFINITY, f64::min);
                let half = (SUBPIX_HALF * scale).min(0.6 * nearest).max(1.5);
                refine(g, w, h, *p, half)
            })
            .collect();
        return Some(BoardCorners {
            cols,
            rows,
            points,
            larger,
        });
    }
    None
}
