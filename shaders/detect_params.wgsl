// The parameter block and shared constants of the detection kernels, prepended to
// shaders/gradient.wgsl and shaders/hough.wgsl when they are loaded (src/detect/gpu.rs). Its Rust
// twin is `HoughParams` in src/detect/hough.rs: the same fields in the same order, all four bytes
// wide, 128 bytes in all (a multiple of 16, as uniform blocks need).

// Threads per workgroup of both kernels' `main`; the voting dispatch is sized from it too.
const WORKGROUP_SIZE: u32 = 64u;
// Largest workgroup count along x of a dispatch.
const MAX_GROUPS_X: u32 = 65535u;
// Sobel rows either side of an edge pixel summed into its vote orientation, the bits of each
// orientation component in a packed edge, and the sub-pixel steps per pixel of its x offset
// (src/detect/gradient.rs: ORIENTATION_HALF_ROWS, ORIENTATION_BITS, SUBPIXEL_STEPS).
const ORIENTATION_HALF_ROWS: u32 = 2u;
const ORIENTATION_BITS: u32 = 14u;
const SUBPIXEL_STEPS: u32 = 16u;
// Vote modes (`Params.mode`).
const MODE_RHO_THETA: u32 = 0u;
const MODE_PENCIL: u32 = 1u;

struct Params {
    // The frame and the band of rows in flight.
    width: u32,
    height: u32,
    first_row: u32,     // first frame row of the band
    band_rows: u32,     // rows in the band
    edge_capacity: u32, // entries the edge list holds
    // The edge test.
    threshold2: f32,    // smallest squared Sobel magnitude of an edge pixel
    tan_band: f32,      // tan(band + gate): largest |gy| / |gx| of an edge pixel
    // The vote.
    mode: u32,          // MODE_RHO_THETA or MODE_PENCIL
    gate: f32,          // half-width of the vote about the gradient's angle, radians
    sin_gate: f32,      // sin(gate)
    // MODE_RHO_THETA: theta bins, rho bins, and the origin of rho.
    thetas: u32,
    theta_min: f32,
    theta_step: f32,
    rhos: u32,
    rho_min: f32,
    rho_step: f32,
    cx: f32,
    cy: f32,
    // MODE_PENCIL: bins along the reference row y_ref, and the vanishing point (homogeneous).
    bins: u32,
    x_min: f32,
    bin_px: f32,
    y_ref: f32,
    vp_x: f32,
    vp_y: f32,
    vp_w: f32,
    // The frame row the gray buffer starts with (the band's first row less its halo).
    gray_first_row: u32,
    // Raw edges taken into the canvas through the edge map (1) or not (0); its nodes along x and
    // y, and 1 / their spacing along each (src/detect/edgemap.rs).
    mapped: u32,
    map_nx: u32,
    map_ny: u32,
    map_inv_step_x: f32,
    map_inv_step_y: f32,
    // Padding to a multiple of 16 bytes.
    pad0: u32,
}


// Zero bytes before the gray rows in the gray buffer of both kernels (GRAY_PAD in src/detect/gpu.rs).
const GRAY_PAD: u32 = 4u;

// Pixel (x, y) of the frame from the band's gray buffer `gray` (declared by each kernel: the
// gradient kernel's binding 1, the voting kernel's binding 5), which holds GRAY_PAD zero bytes and
// then frame rows from gray_first_row.
fn pixel(x: u32, y: u32) -> i32 {
    let s = GRAY_PAD + (y - p.gray_first_row) * p.width + x;
    return i32((gray[s >> 2u] >> ((s & 3u) * 8u)) & 0xffu);
}

// Sobel gradient at interior pixel (x, y) of the frame, read byte by byte.
fn sobel_at(x: u32, y: u32) -> vec2<i32> {
    let a = pixel(x - 1u, y - 1u);
    let b = pixel(x, y - 1u);
    let c = pixel(x + 1u, y - 1u);
    let d = pixel(x - 1u, y);
    let f = pixel(x + 1u, y);
    let g = pixel(x - 1u, y + 1u);
    let h = pixel(x, y + 1u);
    let i = pixel(x + 1u, y + 1u);
    return vec2<i32>((c + 2 * f + i) - (a + 2 * d + g), (g + 2 * h + i) - (a + 2 * b + c));
}

// The vote orientation of edge pixel (x, y): the sum of the Sobel vectors of the pixel and the
// ORIENTATION_HALF_ROWS interior pixels above and below it (CPU twin: detect::gradient::orientation).
fn orientation(x: u32, y: u32) -> vec2<i32> {
    var o = vec2<i32>(0, 0);
    let lo = max(y, ORIENTATION_HALF_ROWS + 1u) - ORIENTATION_HALF_ROWS;
    let hi = min(y + ORIENTATION_HALF_ROWS, p.height - 2u);
    for (var yy = lo; yy <= hi; yy++) {
        o += sobel_at(x, yy);
    }
    return o;
}
