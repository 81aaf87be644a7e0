// Fused radial undistortion + homography warp (Algorithm 1, eqs. 11 and 21), one resampling pass.
//
// For every output pixel: map back through H^-1 to the undistorted input pixel, then through the inverse
// division model in closed form to the raw (distorted) input pixel, and sample bilinearly. Sources outside
// [0, w-1] x [0, h-1] give 0.
//
// Buffers are flat, tightly packed byte streams viewed as u32 words (little-endian samples): the input
// holds rows [src.z, src.z + src.w) of the frame plus two spare words; each invocation writes four consecutive output pixels
// (4 * CHANNELS * BYTES bytes = whole words), so no two invocations share a word.
//
// Specialised per pixel type with pipeline-overridable constants.

override CHANNELS: u32 = 3u;   // samples per pixel, 1..4
override BYTES: u32 = 1u;      // bytes per sample, 1 or 2

struct Params {
    h0: vec4<f32>,    // rows of H^-1: output pixel -> undistorted input pixel (homogeneous)
    h1: vec4<f32>,
    h2: vec4<f32>,
    cam: vec4<f32>,   // fx, fy, cx, cy of the input camera
    dist: vec4<f32>,  // 1/fx, 1/fy, lambda, 1.0 when the division model applies
    src: vec4<u32>,   // frame width, frame height, first row held, rows held
    dst: vec4<u32>,   // output width, output height, first output pixel of this dispatch, pixels in it
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<u32>;

const GROUP_PIXELS: u32 = 4u;

// The bytes of input pixel (x, y), shifted down so sample c starts at bit c * BYTES * 8 of the pair.
// A pixel (at most 8 bytes, aligned to its sample size) always lies within two words.
fn texel(x: u32, y: u32) -> vec2<u32> {
    let off = ((y - p.src.z) * p.src.x + x) * (CHANNELS * BYTES);
    let i = off >> 2u;
    let sh = (off & 3u) * 8u;
    let lo = src[i];
    let hi = src[i + 1u];
    if (sh == 0u) {
        return vec2<u32>(lo, hi);
    }
    return vec2<u32>((lo >> sh) | (hi << (32u - sh)), hi >> sh);
}

// Bits `sh..sh+64` of the word sequence (a, b, c), as a pair; sh in 0..32.
fn window(a: u32, b: u32, c: u32, sh: u32) -> vec2<u32> {
    if (sh == 0u) {
        return vec2<u32>(a, b);
    }
    return vec2<u32>((a >> sh) | (b << (32u - sh)), (b >> sh) | (c << (32u - sh)));
}

// Pixels (x, y) and (x + 1, y) from three word loads (pixels of at most 4 bytes only); `same`
// repeats the first pixel (right border).
fn texel_pair(x: u32, y: u32, same: bool) -> array<vec2<u32>, 2> {
    let bpp = CHANNELS * BYTES;
    let off = ((y - p.src.z) * p.src.x + x) * bpp;
    let i = off >> 2u;
    let w0 = src[i];
    let w1 = src[i + 1u];
    let w2 = src[i + 2u];
    let first = window(w0, w1, w2, (off & 3u) * 8u);
    let off1 = (off & 3u) + select(bpp, 0u, same);
    let k = off1 >> 2u;
    let a = select(select(w0, w1, k == 1u), w2, k == 2u);
    let b = select(select(w1, w2, k == 1u), 0u, k == 2u);
    let second = window(a, b, 0u, (off1 & 3u) * 8u);
    return array<vec2<u32>, 2>(first, second);
}

fn channel(t: vec2<u32>, c: u32) -> f32 {
    let bit = c * BYTES * 8u;
    if (BYTES == 1u) {
        return f32((t.x >> bit) & 0xffu);
    }
    let word = select(t.x, t.y, bit >= 32u);
    return f32((word >> (bit & 31u)) & 0xffffu);
}

// Raw input pixel for output pixel (x, y); w < 0 flags "outside".
fn source_of(x: f32, y: f32) -> vec3<f32> {
    let q = vec3<f32>(x, y, 1.0);
    let hw = dot(p.h2.xyz, q);
    if (hw <= 0.0) {
        return vec3<f32>(0.0, 0.0, -1.0);
    }
    var s = vec2<f32>(dot(p.h0.xyz, q), dot(p.h1.xyz, q)) / hw;
    if (p.dist.w > 0.0) {
        // Inverse division model, r_d = 2 r_u / (1 + sqrt(1 - 4 lambda r_u^2)).
        let n = (s - p.cam.zw) * p.dist.xy;
        let disc = 1.0 - 4.0 * p.dist.z * dot(n, n);
        if (disc < 0.0) {
            return vec3<f32>(0.0, 0.0, -1.0);
        }
        s = n * (2.0 / (1.0 + sqrt(disc))) * p.cam.xy + p.cam.zw;
    }
    let w = f32(p.src.x - 1u);
    let h = f32(p.src.y - 1u);
    if (!(s.x >= 0.0 && s.y >= 0.0 && s.x <= w && s.y <= h)) {
        return vec3<f32>(0.0, 0.0, -1.0);
    }
    return vec3<f32>(s, 1.0);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let invocation = gid.x + gid.y * groups.x * 64u;
    let first = invocation * GROUP_PIXELS;
    if (first >= p.dst.w) {
        return;
    }
    let max_value = select(65535.0, 255.0, BYTES == 1u);
    // Constant trip counts (CHANNELS and BYTES are pipeline constants) let the compiler unroll these
    // loops and keep `words` in registers.
    var words: array<u32, 8>;
    for (var k = 0u; k < 8u; k++) {
        words[k] = 0u;
    }
    let pixel0 = p.dst.z + first;
    var x = pixel0 % p.dst.x;
    var y = pixel0 / p.dst.x;
    for (var i = 0u; i < GROUP_PIXELS; i++) {
        let s = source_of(f32(x), f32(y));
        if (first + i < p.dst.w && s.z >= 0.0) {
            let x0 = u32(floor(s.x));
            let y0 = u32(floor(s.y));
            let x1 = min(x0 + 1u, p.src.x - 1u);
            let y1 = min(y0 + 1u, p.src.y - 1u);
            let fx = s.x - f32(x0);
            let fy = s.y - f32(y0);
            var t00: vec2<u32>;
            var t01: vec2<u32>;
            var t10: vec2<u32>;
            var t11: vec2<u32>;
            if (CHANNELS * BYTES <= 4u) {
                let top = texel_pair(x0, y0, x1 == x0);
                let bottom = texel_pair(x0, y1, x1 == x0);
                t00 = top[0];
                t01 = top[1];
                t10 = bottom[0];
                t11 = bottom[1];
            } else {
                t00 = texel(x0, y0);
                t01 = texel(x1, y0);
                t10 = texel(x0, y1);
                t11 = texel(x1, y1);
            }
            for (var c = 0u; c < CHANNELS; c++) {
                let top = mix(channel(t00, c), channel(t01, c), fx);
                let bottom = mix(channel(t10, c), channel(t11, c), fx);
                let v = u32(clamp(floor(mix(top, bottom, fy) + 0.5), 0.0, max_value));
                let byte = (i * CHANNELS + c) * BYTES;
                words[byte >> 2u] |= v << ((byte & 3u) * 8u);
            }
        }
        x += 1u;
        if (x == p.dst.x) {
            x = 0u;
            y += 1u;
        }
    }
    let base = (first * CHANNELS * BYTES) >> 2u;
    for (var k = 0u; k < CHANNELS * BYTES; k++) {
        dst[base + k] = words[k];
    }
}
