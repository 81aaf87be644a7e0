// Sobel gradients and the edge-pixel test over one band of rows of an 8-bit gray image (the
// undistorted frame); edge pixels are appended to a list for the voting kernel (shaders/hough.wgsl).
//
// Each invocation handles a strip of STRIP_ROWS rows of four consecutive pixels: for each row it
// loads three words of the row below (bytes x0-2 .. x0+5; the two rows above are kept from the
// previous row), forms the Sobel pair's vertical parts, computes the gradients at x0-1 .. x0+4 and
// tests x0 .. x0+3. An edge
// pixel: squared magnitude >= threshold2, a maximum along x (>= left, > right; the first and last
// columns count as 0), |gy| <= |gx| * tan_band. Appended as (x | y << 16, word): the word packs the
// 3x3 gradient (14 bits a component) and the sub-pixel x offset of the magnitude's parabola vertex
// in sixteenths (the top four bits); the vote's five-row orientation is computed by the voting
// kernel (`orientation` in shaders/detect_params.wgsl).
// CPU twin: src/detect/gradient.rs (the same pixels and words, bit for bit).
//
// The gray buffer holds GRAY_PAD zero bytes, then frame rows [gray_first_row, ...): every row the
// band's Sobel gradients and (in the voting pass) orientations read (ORIENTATION_HALF_ROWS + 1 either
// side, within the frame).
// Rows per invocation (GRADIENT_STRIP_ROWS in src/detect/gpu.rs, which sizes the dispatch).
const STRIP_ROWS: u32 = 16u;

// `Params`, WORKGROUP_SIZE and MAX_GROUPS_X come from shaders/detect_params.wgsl, prepended at load.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> gray: array<u32>;
@group(0) @binding(2) var<storage, read_write> edges: array<vec2<u32>>;
@group(0) @binding(3) var<storage, read_write> count: array<atomic<u32>>;


// Bytes x0-2 .. x0+5 of buffer row r, as two vectors of four.
struct Run {
    lo: vec4<i32>,
    hi: vec4<i32>,
}

fn bytes4(w: u32) -> vec4<i32> {
    return vec4<i32>(vec4<u32>(w & 0xffu, (w >> 8u) & 0xffu, (w >> 16u) & 0xffu, w >> 24u));
}

// Bytes x0-2 .. x0+5 of frame row y.
fn run(y: u32, x0: u32) -> Run {
    let s = GRAY_PAD + (y - p.gray_first_row) * p.width + x0 - 2u;
    let i = s >> 2u;
    let sh = (s & 3u) * 8u;
    let a = gray[i];
    let b = gray[i + 1u];
    let c = gray[i + 2u];
    // Funnel shifts; WGSL takes shift counts modulo 32, so sh == 0 is special.
    let lo = select((a >> sh) | (b << (32u - sh)), a, sh == 0u);
    let hi = select((b >> sh) | (c << (32u - sh)), b, sh == 0u);
    return Run(bytes4(lo), bytes4(hi));
}

// The vertical parts of the Sobel pair at the eight byte positions of a run: `smooth` = top + 2 mid
// + bottom (gx = smooth[j + 1] - smooth[j - 1]) and `diff` = bottom - top (gy = diff[j - 1] +
// 2 diff[j] + diff[j + 1]), each as two vectors of four.
struct Columns {
    smooth_lo: vec4<i32>,
    smooth_hi: vec4<i32>,
    diff_lo: vec4<i32>,
    diff_hi: vec4<i32>,
}

fn columns(t: Run, m: Run, b: Run) -> Columns {
    return Columns(t.lo + 2 * m.lo + b.lo, t.hi + 2 * m.hi + b.hi, b.lo - t.lo, b.hi - t.hi);
}

// Sobel gradient at byte position j (1..6) of the runs, from their columns (j is a constant after
// inlining, so the selects fold).
fn sobel(c: Columns, j: u32) -> vec2<i32> {
    let sl = select(c.smooth_lo[(j - 1u) & 3u], c.smooth_hi[(j - 1u) & 3u], j - 1u >= 4u);
    let sr = select(c.smooth_lo[(j + 1u) & 3u], c.smooth_hi[(j + 1u) & 3u], j + 1u >= 4u);
    let dl = select(c.diff_lo[(j - 1u) & 3u], c.diff_hi[(j - 1u) & 3u], j - 1u >= 4u);
    let dm = select(c.diff_lo[j & 3u], c.diff_hi[j & 3u], j >= 4u);
    let dr = select(c.diff_lo[(j + 1u) & 3u], c.diff_hi[(j + 1u) & 3u], j + 1u >= 4u);
    return vec2<i32>(sr - sl, dl + 2 * dm + dr);
}

fn mag2(g: vec2<i32>, x: u32) -> i32 {
    // Border columns count as 0.
    return select(g.x * g.x + g.y * g.y, 0, x == 0u || x + 1u >= p.width);
}

// The packed word of edge pixel (x, y) with 3x3 gradient g whose squared magnitudes at x-1, x, x+1
// are left, m, right: g's components and the sub-pixel offset (the orientation the vote uses is
// computed by the voting kernel, one invocation per edge, rather than here, where a SIMD group
// would run it for each of its few edge pixels).
fn edge_word(g: vec2<i32>, left: i32, m: i32, right: i32) -> u32 {
    let steps = i32(SUBPIXEL_STEPS);
    let den = 2 * (2 * m - left - right);
    var sub = steps / 2;
    if (den > 0) {
        sub = clamp((steps * (right - left) + (steps / 2) * den) / den, 0, steps - 1);
    }
    let mask = (1u << ORIENTATION_BITS) - 1u;
    return (bitcast<u32>(g.x) & mask) | ((bitcast<u32>(g.y) & mask) << ORIENTATION_BITS)
        | (u32(sub) << (2u * ORIENTATION_BITS));
}

// `min_m` is the threshold as an integer: ceil(threshold2), the same test as f32(m) >= threshold2
// for the integer magnitudes (below 2^24, exact in f32).
fn test_and_append(g: vec2<i32>, m: i32, left: i32, right: i32, x: u32, y: u32, min_m: i32) {
    if (x == 0u || x + 1u >= p.width) {
        return;
    }
    if (m >= min_m && m >= left && m > right && f32(abs(g.y)) <= f32(abs(g.x)) * p.tan_band) {
        let vote = edge_word(g, left, m, right);
        let slot = atomicAdd(&count[0], 1u);
        if (slot < p.edge_capacity) {
            edges[slot] = vec2<u32>(x | (y << 16u), vote);
        }
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let k = gid.x + gid.y * groups.x * WORKGROUP_SIZE;
    let w = p.width;
    let per_row = (w + 3u) / 4u;
    let r0 = (k / per_row) * STRIP_ROWS;
    if (r0 >= p.band_rows) {
        return;
    }
    let x0 = (k % per_row) * 4u;
    let min_m = i32(ceil(p.threshold2));
    let y0 = p.first_row + r0;
    let y_end = p.first_row + min(r0 + STRIP_ROWS, p.band_rows);
    // A strip of rows in one column of four pixels: each row after the first loads one new run.
    var t = run(y0 - 1u, x0);
    var m = run(y0, x0);
    for (var y = y0; y < y_end; y++) {
        let b = run(y + 1u, x0);
        let c = columns(t, m, b);
        // Gradients at x0-1 .. x0+4 (byte positions 1..6).
        let g0 = sobel(c, 1u);
        let g1 = sobel(c, 2u);
        let g2 = sobel(c, 3u);
        let g3 = sobel(c, 4u);
        let g4 = sobel(c, 5u);
        let g5 = sobel(c, 6u);
        let m0 = mag2(g0, x0 - 1u);
        let m1 = mag2(g1, x0);
        let m2 = mag2(g2, x0 + 1u);
        let m3 = mag2(g3, x0 + 2u);
        let m4 = mag2(g4, x0 + 3u);
        let m5 = mag2(g5, x0 + 4u);
        test_and_append(g1, m1, m0, m2, x0, y, min_m);
        if (x0 + 1u < w) {
            test_and_append(g2, m2, m1, m3, x0 + 1u, y, min_m);
        }
        if (x0 + 2u < w) {
            test_and_append(g3, m3, m2, m4, x0 + 2u, y, min_m);
        }
        if (x0 + 3u < w) {
            test_and_append(g4, m4, m3, m5, x0 + 3u, y, min_m);
        }
        t = m;
        m = b;
    }
}

// Turns the edge count into the voting kernel's indirect dispatch (WORKGROUP_SIZE edges per
// workgroup, x capped at MAX_GROUPS_X).
@group(0) @binding(4) var<storage, read_write> dispatch: array<u32>;

@compute @workgroup_size(1)
fn dispatch_args() {
    let n = min(atomicLoad(&count[0]), p.edge_capacity);
    let groups = (n + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let x = clamp(groups, 1u, MAX_GROUPS_X);
    dispatch[0] = x;
    dispatch[1] = select((groups + x - 1u) / x, 0u, groups == 0u);
    dispatch[2] = 1u;
}
