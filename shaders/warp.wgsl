// Fused radial undistortion + homography warp (Algorithm 1, eqs. 11 and 21), one resampling pass.
//
// For every output pixel: map back through H^-1 to the undistorted input pixel, then through the
// camera's forward lens model in closed form to the raw (distorted) input pixel, and sample bilinearly.
// Sources outside [0, w-1] x [0, h-1] give 0. The model (MODEL: division, radtan or equidistant; CPU
// twin: MapF32::span in src/warp/mod.rs) is an override constant fixed when the pipeline is created,
// so no pixel branches on it.
//
// The input texture holds rows [src.z, src.z + src.w) of the frame, either one texel per pixel in
// image coordinates (IMAGE_LAYOUT: r8/r16/r32/rg32uint by pixel size; one textureGather returns a
// pixel's 2x2 neighbourhood, which lavapipe runs in about 40% fewer instructions than four loads) or,
// for frames wider than the adapter's largest texture, the rows' bytes as u32 words, 4096 per texture
// row, plus a spare row. RGB pixels arrive padded to 4 (8) bytes. The output is a storage buffer of
// tightly packed little-endian pixels in which each invocation writes four consecutive pixels
// (4 * CHANNELS * BYTES bytes = whole words), so no two invocations share a word.
//
// Specialised per pixel type with pipeline-overridable constants.

override CHANNELS: u32 = 3u;   // samples per pixel, 1..4
override BYTES: u32 = 1u;      // bytes per sample, 1 or 2
override SRC_BPP: u32 = 4u;    // bytes per input pixel in the texture (RGB8 / RGB16 arrive expanded to 4 / 8)
override IMAGE_LAYOUT: bool = true; // one texel per input pixel (else bytes as words, 4096 a row)
// The lens model (src/warp/mod.rs MODEL_DIVISION, MODEL_RADTAN, MODEL_EQUIDISTANT).
override MODEL: u32 = 0u;
const MODEL_DIVISION: u32 = 0u;
const MODEL_RADTAN: u32 = 1u;
const MODEL_EQUIDISTANT: u32 = 2u;

struct Params {
    h0: vec4<f32>,    // rows of H^-1: output pixel -> undistorted input pixel (homogeneous)
    h1: vec4<f32>,
    h2: vec4<f32>,
    cam: vec4<f32>,   // fx, fy, cx, cy of the input camera
    dist: vec4<f32>,  // 1/fx, 1/fy, lambda (division), largest r_u^2 the forward model is used at
    coef0: vec4<f32>, // radtan k1, k2, p1, p2; equidistant k1..k4
    coef1: vec4<f32>, // radtan k3, k4, k5, k6
    src: vec4<u32>,   // frame width, frame height, first row held, rows held
    dst: vec4<u32>,   // output width, output height, first output pixel of this dispatch, pixels in it
    texel: vec4<f32>, // 1 / texture width, 1 / texture height, frame width - 1, frame height - 1
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var src: texture_2d<u32>;

const TEXTURE_ROW_SHIFT: u32 = 12u; // 4096 words per texture row

// Word i of the input bytes (stored as a 2-D r32uint texture, 4096 words a row).
fn word(i: u32) -> u32 {
    return textureLoad(src, vec2<u32>(i & ((1u << TEXTURE_ROW_SHIFT) - 1u), i >> TEXTURE_ROW_SHIFT), 0).x;
}
@group(0) @binding(2) var<storage, read_write> dst: array<u32>;
@group(0) @binding(3) var taps: sampler; // nearest, clamp to edge: for textureGather

// Output pixels per invocation.
const GROUP_PIXELS: u32 = 4u;
// Threads per workgroup.
const WORKGROUP_SIZE: u32 = 256u;

// The bytes of input pixel (x, y), shifted down so sample c starts at bit c * BYTES * 8 of the pair.
// A pixel (at most 8 bytes, aligned to its sample size) always lies within two words.
fn texel(x: u32, y: u32) -> vec2<u32> {
    let off = ((y - p.src.z) * p.src.x + x) * SRC_BPP;
    let i = off >> 2u;
    let sh = (off & 3u) * 8u;
    return window(word(i), word(i + 1u), 0u, sh);
}

// Bits `sh..sh+64` of the word sequence (a, b, c), as a pair; sh in 0..32.
fn window(a: u32, b: u32, c: u32, sh: u32) -> vec2<u32> {
    // WGSL takes shift counts modulo 32, so the carried-in bits are masked off when sh == 0.
    let carry_b = select(b << (32u - sh), 0u, sh == 0u);
    let carry_c = select(c << (32u - sh), 0u, sh == 0u);
    return vec2<u32>((a >> sh) | carry_b, (b >> sh) | carry_c);
}

// Pixels (x, y) and (x + 1, y) from three word loads (pixels of at most 4 bytes only); `same`
// repeats the first pixel (right border).
fn texel_pair(x: u32, y: u32, same: bool) -> array<vec2<u32>, 2> {
    let bpp = SRC_BPP;
    let off = ((y - p.src.z) * p.src.x + x) * bpp;
    let i = off >> 2u;
    let w0 = word(i);
    let w1 = word(i + 1u);
    // Two pixels of 1, 2 or 4 bytes (aligned to their size) lie within two words (RGB arrives
    // padded to 4 bytes a pixel).
    let w2 = 0u;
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

// atan(x) for x >= 0: a degree-8 polynomial in x^2 on [0, 1] (1.1e-7 rad in f32) and pi/2 - atan(1/x)
// beyond; WGSL's own atan may be 4096 ulp off. CPU twin: atan_nonneg_f32 in src/warp/mod.rs.
const ATAN_POLY = array<f32, 9>(0.9999999, -0.33332658, 0.19986536, -0.14164317, 0.105072595,
    -0.07247825, 0.039898083, -0.014457785, 0.002468016);
fn atan_nonneg(x: f32) -> f32 {
    let inv = x > 1.0;
    let t = select(x, 1.0 / x, inv);
    let t2 = t * t;
    var q = ATAN_POLY[8];
    for (var k = 7; k >= 0; k--) {
        q = q * t2 + ATAN_POLY[k];
    }
    let a = t * q;
    return select(a, 1.5707964 - a, inv);
}

// The forward lens model: undistorted normalised n -> distorted normalised; z = 1 where defined.
fn forward_model(n: vec2<f32>) -> vec3<f32> {
    let r2 = dot(n, n);
    if (MODEL == MODEL_RADTAN) {
        let k1 = p.coef0.x;
        let k2 = p.coef0.y;
        let p1 = p.coef0.z;
        let p2 = p.coef0.w;
        let a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * p.coef1.x));
        let b = 1.0 + r2 * (p.coef1.y + r2 * (p.coef1.z + r2 * p.coef1.w));
        let f = a / b;
        let d = vec2<f32>(n.x * f + 2.0 * p1 * n.x * n.y + p2 * (r2 + 2.0 * n.x * n.x),
            n.y * f + p1 * (r2 + 2.0 * n.y * n.y) + 2.0 * p2 * n.x * n.y);
        return vec3<f32>(d, select(-1.0, 1.0, r2 <= p.dist.w));
    } else if (MODEL == MODEL_EQUIDISTANT) {
        let r = sqrt(r2);
        let theta = atan_nonneg(r);
        let t2 = theta * theta;
        let k = p.coef0;
        let theta_d = theta * (1.0 + t2 * (k.x + t2 * (k.y + t2 * (k.z + t2 * k.w))));
        let s = select(1.0, theta_d / r, r > 1e-8);
        return vec3<f32>(n * s, select(-1.0, 1.0, r2 <= p.dist.w));
    }
    // Division, r_d = 2 r_u / (1 + sqrt(1 - 4 lambda r_u^2)); no distortion is lambda = 0.
    let disc = 1.0 - 4.0 * p.dist.z * r2;
    return vec3<f32>(n * (2.0 / (1.0 + sqrt(max(disc, 0.0)))), select(-1.0, 1.0, disc >= 0.0));
}

// How far outside the pixel centres a source is still on the border, pixels (warp::SOURCE_SLACK_PX).
const SOURCE_SLACK: f32 = 0.0078125;

// Raw input pixel for output pixel (x, y); z < 0 flags "outside" (by more than SOURCE_SLACK; a source
// within it is clamped onto the border by the caller). Branch-free: every lane of a SIMD
// implementation (lavapipe) runs the same instructions. Without distortion lambda = 0 and the
// camera terms are (1, 1, 0, 0), so the radial step is exactly the identity.
fn source_of(x: f32, y: f32) -> vec3<f32> {
    let q = vec3<f32>(x, y, 1.0);
    let hw = dot(p.h2.xyz, q);
    let u = vec2<f32>(dot(p.h0.xyz, q), dot(p.h1.xyz, q)) * (1.0 / hw);
    let n = (u - p.cam.zw) * p.dist.xy;
    let d = forward_model(n);
    let s = d.xy * p.cam.xy + p.cam.zw;
    let lo = vec2<f32>(-SOURCE_SLACK);
    let hi = p.texel.zw + SOURCE_SLACK;
    let valid = hw > 0.0 && d.z > 0.0 && all(s >= lo) && all(s <= hi);
    return vec3<f32>(s, select(-1.0, 1.0, valid));
}

// Output pixel (x, y), its samples packed little-endian into a pair of words (bits c * BYTES * 8 on).
fn shade(x: u32, y: u32) -> vec2<u32> {
    var packed = vec2<u32>(0u, 0u);
    let mapped = source_of(f32(x), f32(y));
    // Branch-free: outside sources are clamped for addressing and their result discarded.
    let s = clamp(mapped.xy, vec2<f32>(0.0), p.texel.zw);
    let max_value = select(65535.0, 255.0, BYTES == 1u);
    // s >= 0 here, so truncation is the floor.
    let x0 = u32(s.x);
    let y0 = u32(s.y);
    let x1 = min(x0 + 1u, p.src.x - 1u);
    let y1 = min(y0 + 1u, p.src.y - 1u);
    let fx = s.x - f32(x0);
    let fy = s.y - f32(y0);
    var t00: vec2<u32>;
    var t01: vec2<u32>;
    var t10: vec2<u32>;
    var t11: vec2<u32>;
    if (IMAGE_LAYOUT) {
        // The 2x2 neighbourhood in one call: sample at the corner shared by (x0, y0) and
        // (x0 + 1, y0 + 1). Clamping to the edge repeats the last column or row, whose weight is 0.
        // (The product with the reciprocal lands within a few 2^-24 of the corner, half a texel from
        // where the footprint would change.)
        let uv = (vec2<f32>(f32(x0), f32(y0 - p.src.z)) + 1.0) * p.texel.xy;
        let lo = textureGather(0, src, taps, uv);
        var hi = vec4<u32>(0u);
        if (SRC_BPP == 8u) {
            hi = textureGather(1, src, taps, uv);
        }
        // Gather order: (x0, y0 + 1), (x0 + 1, y0 + 1), (x0 + 1, y0), (x0, y0).
        t00 = vec2<u32>(lo.w, hi.w);
        t01 = vec2<u32>(lo.z, hi.z);
        t10 = vec2<u32>(lo.x, hi.x);
        t11 = vec2<u32>(lo.y, hi.y);
    } else if (SRC_BPP <= 4u) {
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
    if (BYTES == 1u) {
        // All (up to four) 8-bit samples at once; pack4x8unorm rounds to nearest. Bytes beyond the
        // pixel (the neighbour's) are masked off.
        let top = mix(unpack4x8unorm(t00.x), unpack4x8unorm(t01.x), fx);
        let bottom = mix(unpack4x8unorm(t10.x), unpack4x8unorm(t11.x), fx);
        let mask = 0xffffffffu >> ((4u - min(CHANNELS, 4u)) * 8u);
        packed.x = pack4x8unorm(mix(top, bottom, fy)) & mask;
        return select(vec2<u32>(0u), packed, vec2<bool>(mapped.z > 0.0));
    }
    for (var c = 0u; c < CHANNELS; c++) {
        let top = mix(channel(t00, c), channel(t01, c), fx);
        let bottom = mix(channel(t10, c), channel(t11, c), fx);
        let v = u32(clamp(floor(mix(top, bottom, fy) + 0.5), 0.0, max_value));
        let bit = c * BYTES * 8u;
        if (bit < 32u) {
            packed.x |= v << bit;
        } else {
            packed.y |= v << (bit - 32u);
        }
    }
    return select(vec2<u32>(0u), packed, vec2<bool>(mapped.z > 0.0));
}

// The output row holding pixel `i` (row-major), without an integer division: lavapipe has no
// vector integer divide, so `i / width` would run lane by lane (it took a sixth of the kernel's
// time in isolation). The f32 quotient is within 1/16 of the true one (quotients are at most 2^16,
// the largest output side, and the conversion, WGSL's 2.5-ulp reciprocal and the product err by a
// few 2^-24 together), so its truncation is off by at most one, and two exact integer checks
// correct it (tested on the CPU in the same operations: src/warp/gpu.rs).
fn row_of(i: u32) -> u32 {
    let w = p.dst.x;
    var q = u32(f32(i) * (1.0 / f32(w)));
    q = select(q, q - 1u, q * w > i);
    return select(q, q + 1u, (q + 1u) * w <= i);
}

// The next output pixel position in row-major order.
fn advance(q: vec2<u32>) -> vec2<u32> {
    let wrap = q.x + 1u == p.dst.x;
    return vec2<u32>(select(q.x + 1u, 0u, wrap), q.y + select(0u, 1u, wrap));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let invocation = gid.x + gid.y * groups.x * WORKGROUP_SIZE;
    let first = invocation * GROUP_PIXELS;
    if (first >= p.dst.w) {
        return;
    }
    // Four consecutive pixels; those past the end of the dispatch are written as 0 into padding.
    let pixel0 = p.dst.z + first;
    let row = row_of(pixel0);
    let q0 = vec2<u32>(pixel0 - row * p.dst.x, row);
    let q1 = advance(q0);
    let q2 = advance(q1);
    let q3 = advance(q2);
    let a = shade(q0.x, q0.y);
    let b = select(vec2<u32>(0u), shade(q1.x, q1.y), first + 1u < p.dst.w);
    let c = select(vec2<u32>(0u), shade(q2.x, q2.y), first + 2u < p.dst.w);
    let d = select(vec2<u32>(0u), shade(q3.x, q3.y), first + 3u < p.dst.w);
    // Concatenate the four pixels' bytes into CHANNELS * BYTES words (no private arrays: constant
    // branches on the pixel size).
    let base = (first * CHANNELS * BYTES) >> 2u;
    switch (CHANNELS * BYTES) {
        case 1u: {
            dst[base] = a.x | (b.x << 8u) | (c.x << 16u) | (d.x << 24u);
        }
        case 2u: {
            dst[base] = a.x | (b.x << 16u);
            dst[base + 1u] = c.x | (d.x << 16u);
        }
        case 3u: {
            dst[base] = a.x | (b.x << 24u);
            dst[base + 1u] = (b.x >> 8u) | (c.x << 16u);
            dst[base + 2u] = (c.x >> 16u) | (d.x << 8u);
        }
        case 4u: {
            dst[base] = a.x;
            dst[base + 1u] = b.x;
            dst[base + 2u] = c.x;
            dst[base + 3u] = d.x;
        }
        case 6u: {
            dst[base] = a.x;
            dst[base + 1u] = a.y | (b.x << 16u);
            dst[base + 2u] = (b.x >> 16u) | (b.y << 16u);
            dst[base + 3u] = c.x;
            dst[base + 4u] = c.y | (d.x << 16u);
            dst[base + 5u] = (d.x >> 16u) | (d.y << 16u);
        }
        default: {
            dst[base] = a.x;
            dst[base + 1u] = a.y;
            dst[base + 2u] = b.x;
            dst[base + 3u] = b.y;
            dst[base + 4u] = c.x;
            dst[base + 5u] = c.y;
            dst[base + 6u] = d.x;
            dst[base + 7u] = d.y;
        }
    }
}
