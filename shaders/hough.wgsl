// Hough voting with atomics, one invocation per edge pixel of the list shaders/gradient.wgsl built
// (dispatched indirectly from its count).
//
// Mode 0 (rho-theta): the edge votes for every theta bin within gate.z of its gradient angle,
// rho = (x - cx) cos + (y - cy) sin, cos and sin from the shared theta table. Mode 1 (pencil): one vote
// for the line through it and the vanishing point point.xyz, binned where that line crosses the
// reference row, if its gradient is within gate.z of perpendicular to the line.
// CPU twin: src/detect/hough.rs (same f32 arithmetic; rare one-bin differences from atan2 / fma).

struct Params {
    size: vec4<u32>,   // width, height, mode, thetas (mode 0) or bins (mode 1)
    space: vec4<f32>,  // theta_min, theta_step, rho_min, rho_step | x_min, bin_px, y_ref, 0
    point: vec4<f32>,  // cx, cy | vanishing point x, y, w
    gate: vec4<f32>,   // threshold^2, tan(band + gate), gate, sin(gate)
    counts: vec4<u32>, // rhos, first row of the band, rows in the band, capacity of the edge list
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> edges: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read> table: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> acc: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read> count: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.x + gid.y * groups.x * 64u;
    if (i >= min(count[0], p.counts.w)) {
        return;
    }
    let e = edges[i];
    let xf = f32(e.x & 0xffffu);
    let yf = f32(e.x >> 16u);
    var g = vec2<i32>(bitcast<i32>(e.y << 16u) >> 16u, bitcast<i32>(e.y) >> 16u);
    // Both edge polarities vote for the same line.
    if (g.x < 0) {
        g = -g;
    }
    let gf = vec2<f32>(g);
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
