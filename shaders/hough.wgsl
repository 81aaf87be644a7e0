// Hough voting with atomics over the gradients of one band of rows (one invocation per pixel).
//
// An edge pixel: Sobel magnitude^2 at least gate.x, a maximum along x, gradient within the band
// |gy| <= |gx| tan(band + gate). Mode 0 (rho-theta): it votes for every theta bin within gate.z of its
// gradient angle, rho = (x - cx) cos + (y - cy) sin from the shared theta table. Mode 1 (pencil): one
// vote for the line through it and the vanishing point point.xyz, binned where that line crosses the
// reference row, if its gradient is within gate.z of perpendicular to the line.
// CPU twin: `src/detect/hough.rs` (same f32 arithmetic; rare one-bin differences from atan2 / fma).

struct Params {
    size: vec4<u32>,   // width, height, mode, thetas (mode 0) or bins (mode 1)
    space: vec4<f32>,  // theta_min, theta_step, rho_min, rho_step | x_min, bin_px, y_ref, 0
    point: vec4<f32>,  // cx, cy | vanishing point x, y, w
    gate: vec4<f32>,   // threshold^2, tan(band + gate), gate, sin(gate)
    counts: vec4<u32>, // rhos, first row of the band, rows in the band
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> grad: array<u32>;
@group(0) @binding(2) var<storage, read> table: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> acc: array<atomic<u32>>;

fn unpack(g: u32) -> vec2<i32> {
    return vec2<i32>(bitcast<i32>(g << 16u) >> 16u, bitcast<i32>(g) >> 16u);
}

fn mag2(g: vec2<i32>) -> i32 {
    return g.x * g.x + g.y * g.y;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.x + gid.y * groups.x * 64u;
    let w = p.size.x;
    if (i >= w * p.counts.z) {
        return;
    }
    let x = i % w;
    if (x == 0u || x + 1u >= w) {
        return;
    }
    let y = i / w + p.counts.y;
    var g = unpack(grad[i]);
    let m = mag2(g);
    let left = mag2(unpack(grad[i - 1u]));
    let right = mag2(unpack(grad[i + 1u]));
    if (!(f32(m) >= p.gate.x && m >= left && m > right && f32(abs(g.y)) <= f32(abs(g.x)) * p.gate.y)) {
        return;
    }
    // Both edge polarities vote for the same line.
    if (g.x < 0) {
        g = -g;
    }
    let gf = vec2<f32>(g);
    let xf = f32(x);
    let yf = f32(y);
    if (p.size.z == 0u) {
        let thetas = i32(p.size.w);
        let angle = atan2(gf.y, gf.x);
        let lo = max(i32(ceil((angle - p.gate.z - p.space.x) / p.space.y)), 0);
        let hi = min(i32(floor((angle + p.gate.z - p.space.x) / p.space.y)), thetas - 1);
        let rhos = i32(p.counts.x);
        let dx = xf - p.point.x;
        let dy = yf - p.point.y;
        for (var t = lo; t <= hi; t++) {
            let cs = table[t];
            let rho = dx * cs.x + dy * cs.y;
            let r = i32(floor((rho - p.space.z) / p.space.w));
            if (r >= 0 && r < rhos) {
                atomicAdd(&acc[u32(t * rhos + r)], 1u);
            }
        }
    } else {
        let d = vec2<f32>(p.point.x - xf * p.point.z, p.point.y - yf * p.point.z);
        let dn = length(d);
        let gn = length(gf);
        if (abs(dot(gf, d)) > gn * dn * p.gate.w || abs(d.y) < 1e-6 * dn) {
            return;
        }
        let x_ref = xf + (p.space.z - yf) * (d.x / d.y);
        let b = i32(floor((x_ref - p.space.x) / p.space.y));
        if (b >= 0 && b < i32(p.size.w)) {
            atomicAdd(&acc[u32(b)], 1u);
        }
    }
}
