// Hough voting with atomics, one invocation per edge pixel of the list shaders/gradient.wgsl built
// (dispatched indirectly from its count).
//
// Each edge votes at its sub-pixel position with its orientation (both from the gradient kernel),
// taken into the canvas through the edge map first when the edges are a raw frame's.
// MODE_RHO_THETA: the edge votes for every theta bin within `gate` of its gradient angle,
// rho = (x - cx) cos + (y - cy) sin, cos and sin from the shared theta table. MODE_PENCIL: one vote
// for the line through it and the vanishing point (vp_x, vp_y, vp_w), binned where that line crosses
// the reference row y_ref, if its gradient is within `gate` of perpendicular to the line.
// CPU twin: src/detect/hough.rs (same f32 arithmetic; rare one-bin differences from atan2 / fma).
// `Params` and WORKGROUP_SIZE come from shaders/detect_params.wgsl, prepended at load.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> edges: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read> table: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> acc: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read> count: array<u32>;
// The band's gray rows (as the gradient kernel's): the orientation is computed here.
@group(0) @binding(5) var<storage, read> gray: array<u32>;
// The edge map (src/detect/edgemap.rs): per node the canvas position and J^-T (two vec4 a node),
// used when p.mapped == 1 (the edges are a raw frame's); a placeholder otherwise.
@group(0) @binding(6) var<storage, read> emap: array<vec4<f32>>;

// The edge map at a raw point: canvas position and J^-T (row-major).
struct MapAt {
    pos: vec2<f32>,
    inv_t: vec4<f32>,
}

// The nodes about raw point `pos` interpolated bilinearly (CPU twin: EdgeMap::at, the same f32
// operations).
fn map_at(pos: vec2<f32>) -> MapAt {
    let f = pos * vec2<f32>(p.map_inv_step_x, p.map_inv_step_y);
    let cell = clamp(floor(f), vec2<f32>(0.0), vec2<f32>(f32(p.map_nx - 2u), f32(p.map_ny - 2u)));
    let t = f.x - cell.x;
    let s = f.y - cell.y;
    let k = u32(cell.y) * p.map_nx + u32(cell.x);
    let k1 = k + p.map_nx;
    let top0 = emap[2u * k] + (emap[2u * (k + 1u)] - emap[2u * k]) * t;
    let bottom0 = emap[2u * k1] + (emap[2u * (k1 + 1u)] - emap[2u * k1]) * t;
    let v0 = top0 + (bottom0 - top0) * s;
    let top1 = emap[2u * k + 1u] + (emap[2u * (k + 1u) + 1u] - emap[2u * k + 1u]) * t;
    let bottom1 = emap[2u * k1 + 1u] + (emap[2u * (k1 + 1u) + 1u] - emap[2u * k1 + 1u]) * t;
    let v1 = top1 + (bottom1 - top1) * s;
    return MapAt(v0.xy, vec4<f32>(v0.zw, v1.xy));
}

// A raw gradient in the canvas: J^-T times it (CPU twin: MapAt::gradient).
fn map_gradient(a: MapAt, g: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(a.inv_t.x * g.x + a.inv_t.y * g.y, a.inv_t.z * g.x + a.inv_t.w * g.y);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.x + gid.y * groups.x * WORKGROUP_SIZE;
    if (i >= min(count[0], p.edge_capacity)) {
        return;
    }
    let e = edges[i];
    // The packed word (shaders/gradient.wgsl): the 3x3 gradient in two fields of ORIENTATION_BITS,
    // then the sub-pixel x offset in SUBPIXEL_STEPS-ths of a pixel; the vote's orientation is the
    // five-row sum, computed from the band's gray rows.
    let dx = (f32(e.y >> (2u * ORIENTATION_BITS)) + 0.5) / f32(SUBPIXEL_STEPS) - 0.5;
    var xf = f32(e.x & 0xffffu) + dx;
    var yf = f32(e.x >> 16u);
    var gf = vec2<f32>(orientation(e.x & 0xffffu, e.x >> 16u));
    if (p.mapped == 1u) {
        // The edge test's magnitude again, in the canvas: the 3x3 gradient of the edge word
        // (two's complement fields) through the map.
        let sobel = vec2<i32>(bitcast<i32>(e.y << (32u - ORIENTATION_BITS)),
            bitcast<i32>(e.y << (32u - 2u * ORIENTATION_BITS))) >> vec2<u32>(32u - ORIENTATION_BITS);
        // (The table interpolated once, for both gradients.)
        let at = map_at(vec2<f32>(xf, yf));
        let s = map_gradient(at, vec2<f32>(sobel));
        if (s.x * s.x + s.y * s.y < p.threshold2) {
            return;
        }
        xf = at.pos.x;
        yf = at.pos.y;
        gf = map_gradient(at, gf);
    }
    // Both edge polarities vote for the same line.
    if (gf.x < 0.0) {
        gf = -gf;
    }
    if (p.mode == MODE_RHO_THETA) {
        let thetas = i32(p.thetas);
        let angle = atan2(gf.y, gf.x);
        let lo = max(i32(ceil((angle - p.gate - p.theta_min) / p.theta_step)), 0);
        let hi = min(i32(floor((angle + p.gate - p.theta_min) / p.theta_step)), thetas - 1);
        let rhos = i32(p.rhos);
        let dx = xf - p.cx;
        let dy = yf - p.cy;
        for (var t = lo; t <= hi; t++) {
            let cs = table[t];
            let rho = dx * cs.x + dy * cs.y;
            let r = i32(floor((rho - p.rho_min) / p.rho_step));
            if (r >= 0 && r < rhos) {
                atomicAdd(&acc[u32(t * rhos + r)], 1u);
            }
        }
    } else {
        let d = vec2<f32>(p.vp_x - xf * p.vp_w, p.vp_y - yf * p.vp_w);
        let dn = length(d);
        let gn = length(gf);
        if (abs(dot(gf, d)) > gn * dn * p.sin_gate || abs(d.y) < 1e-6 * dn) {
            return;
        }
        let x_ref = xf + (p.y_ref - yf) * (d.x / d.y);
        let b = i32(floor((x_ref - p.x_min) / p.bin_px));
        if (b >= 0 && b < i32(p.bins)) {
            atomicAdd(&acc[u32(b)], 1u);
        }
    }
}
