// 3x3 Sobel gradient of an 8-bit gray image (the undistorted frame), one invocation per pixel.
//
// Input: the gray rows of one band, four pixels per u32 word (little-endian), starting one row above
// the band (row `band.z - 1` of the frame). Output: one u32 per pixel of the band's rows, gx in the
// low 16 bits and gy in the high 16 bits (two's complement), 0 in the first and last columns.
// CPU twin: `src/detect/gradient.rs` (bit-exact).

struct Params {
    size: vec4<u32>, // frame width, frame height, first row of the band, rows in the band
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> gray: array<u32>;
@group(0) @binding(2) var<storage, read_write> grad: array<u32>;

// Pixel (x, r) of the gray buffer (r = 0 is the row above the band).
fn px(x: u32, r: u32) -> i32 {
    let i = r * p.size.x + x;
    return i32((gray[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.x + gid.y * groups.x * 64u;
    let w = p.size.x;
    if (i >= w * p.size.w) {
        return;
    }
    let x = i % w;
    let r = i / w + 1u; // row in the gray buffer
    if (x == 0u || x + 1u >= w) {
        grad[i] = 0u;
        return;
    }
    let a = px(x - 1u, r - 1u);
    let b = px(x, r - 1u);
    let c = px(x + 1u, r - 1u);
    let d = px(x - 1u, r);
    let f = px(x + 1u, r);
    let g = px(x - 1u, r + 1u);
    let h = px(x, r + 1u);
    let k = px(x + 1u, r + 1u);
    let gx = (c + 2 * f + k) - (a + 2 * d + g);
    let gy = (g + 2 * h + k) - (a + 2 * b + c);
    grad[i] = (bitcast<u32>(gx) & 0xffffu) | (bitcast<u32>(gy) << 16u);
}
