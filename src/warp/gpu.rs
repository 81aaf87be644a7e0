//! The fused warp on the GPU: the kernel (`shaders/warp.wgsl`, one pipeline per pixel type, created
//! once and cached) and [`GpuWarper`], which owns reusable buffers on a borrowed device, splits frames
//! larger than the device's storage-binding limit into bands of rows (planned by [`super::tiles`]),
//! and double-buffers so the upload of frame n+1 overlaps the work on frame n. [`GpuWarperOptions`]
//! caps the binding size and picks the input layout.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use glam::Vec4;

use super::tiles::{self, TileCost, TileLimits};
use super::WarpMap;
use crate::error::{Error, Result};
use crate::gpu::checked;
use crate::gpu::layout::{bind_group_layout, BindingKind};
use crate::image::{Image, ImageView, ImageViewMut, PixelFormat};

pub use super::tiles::Tile;

/// The kernel's WGSL source (entry point `main`).
pub const WARP_WGSL: &str = include_str!("../../shaders/warp.wgsl");
/// Words per row of the input texture in the words layout (`1 << TEXTURE_ROW_SHIFT` in the shader).
pub const TEXTURE_ROW_WORDS: u32 = 4096;
const TEXTURE_ROW_BYTES: u64 = TEXTURE_ROW_WORDS as u64 * 4;
/// Threads per workgroup of the kernel's `main` (`WORKGROUP_SIZE` in the shader); the dispatch grid
/// is sized from it.
pub const WORKGROUP_SIZE: u32 = 256;
/// Output pixels per invocation (`GROUP_PIXELS` in the shader): the output is written in groups of
/// this many pixels.
pub const GROUP_PIXELS: u64 = 4;
/// Bytes the words layout may read past a band's last input byte (runs of up to three words).
const SRC_TAIL_BYTES: u64 = 12;
/// Smallest binding cap [`GpuWarperOptions::max_binding_bytes`] takes effect with, bytes.
const MIN_BINDING_BYTES: u64 = 256;

/// Bindings of `shaders/warp.wgsl`: the parameters, the input texture, the output pixels, and the
/// sampler `textureGather` uses.
const WARP_BINDINGS: [BindingKind; 4] = [
    BindingKind::Uniform,
    BindingKind::Texture {
        sample_type: wgpu::TextureSampleType::Uint,
        view_dimension: wgpu::TextureViewDimension::D2,
    },
    BindingKind::StorageReadWrite,
    BindingKind::Sampler(wgpu::SamplerBindingType::NonFiltering),
];

/// The uniform block of `shaders/warp.wgsl` (`Params`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Params {
    h0: [f32; 4],
    h1: [f32; 4],
    h2: [f32; 4],
    cam: [f32; 4],
    dist: [f32; 4],
    coef0: [f32; 4],
    coef1: [f32; 4],
    src: [u32; 4],
    dst: [u32; 4],
    texel: [f32; 4],
}

/// The warp kernel: bind-group layout, pipeline layout, shader module, and one pipeline per pixel type,
/// input layout and lens model kind (the model is an override constant: no per-pixel branch on it).
pub struct WarpKernel {
    layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    module: wgpu::ShaderModule,
    pipelines: HashMap<(PixelFormat, bool, u32), wgpu::ComputePipeline>,
}

impl WarpKernel {
    /// Compiles the shader on `device`.
    pub fn new(device: &wgpu::Device) -> Result<Self> {
        checked(device, "creating the warp kernel", || {
            let layout = bind_group_layout(device, "warp", &WARP_BINDINGS);
            let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("warp"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("warp.wgsl"),
                source: wgpu::ShaderSource::Wgsl(WARP_WGSL.into()),
            });
            WarpKernel {
                layout,
                pipeline_layout,
                module,
                pipelines: HashMap::new(),
            }
        })
    }

    /// The pipeline specialised for `format`, the input layout and the lens model kind
    /// ([`crate::warp::MODEL_DIVISION`] and the others), created on first use.
    fn pipeline(
        &mut self,
        device: &wgpu::Device,
        format: PixelFormat,
        image_layout: bool,
        model: u32,
    ) -> Result<wgpu::ComputePipeline> {
        if let Some(p) = self.pipelines.get(&(format, image_layout, model)) {
            return Ok(p.clone());
        }
        let constants = [
            ("MODEL", model as f64),
            ("IMAGE_LAYOUT", if image_layout { 1.0 } else { 0.0 }),
            ("CHANNELS", format.channels() as f64),
            ("SRC_BPP", texture_bytes_per_pixel(format) as f64),
            ("BYTES", format.bytes_per_channel() as f64),
        ];
        let pipeline = checked(device, "creating the warp pipeline", || {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("warp"),
                layout: Some(&self.pipeline_layout),
                module: &self.module,
                entry_point: Some("main"),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            })
        })?;
        self.pipelines
            .insert((format, image_layout, model), pipeline.clone());
        Ok(pipeline)
    }
}

/// Bytes per input pixel in the texture: RGB8 is expanded to four bytes on upload (a fourth, unused
/// byte per pixel), so the kernel reads each input pixel with one aligned word load instead of two
/// or three unaligned ones (on lavapipe every per-lane load is scalarised; this saves about a fifth
/// of the kernel's instructions).
pub fn texture_bytes_per_pixel(format: PixelFormat) -> u32 {
    match format {
        PixelFormat::Rgb8 => 4,
        PixelFormat::Rgb16 => 8,
        other => other.bytes_per_pixel(),
    }
}

/// The texel format of the image-layout input texture for a pixel type (one texel per pixel).
fn texel_format(format: PixelFormat) -> wgpu::TextureFormat {
    match texture_bytes_per_pixel(format) {
        1 => wgpu::TextureFormat::R8Uint,
        2 => wgpu::TextureFormat::R16Uint,
        4 => wgpu::TextureFormat::R32Uint,
        _ => wgpu::TextureFormat::Rg32Uint,
    }
}

/// How the input sits in the texture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct InputShape {
    /// One texel per input pixel in image coordinates, read with `textureGather` (one call returns a
    /// pixel's whole 2x2 neighbourhood); otherwise the bytes as words, `TEXTURE_ROW_WORDS` a row
    /// (frames wider than the adapter's largest texture).
    image_layout: bool,
    /// Texture width in texels and its format.
    width: u32,
    format: wgpu::TextureFormat,
    /// Bytes per texture row in the staging buffer (a multiple of 256).
    pitch: u64,
    /// Texture rows needed.
    rows: u32,
}

/// Four RGB pixels (12 bytes) as RGBX (16 bytes).
#[inline]
fn expand4(s: &[u8]) -> [u8; 16] {
    let w = |i: usize| u32::from_le_bytes([s[i], s[i + 1], s[i + 2], s[i + 3]]);
    let (a, b, c) = (w(0), w(4), w(8));
    let px = [
        a & 0x00ff_ffff,
        (a >> 24) | ((b & 0xffff) << 8),
        (b >> 16) | ((c & 0xff) << 16),
        c >> 8,
    ];
    let mut out = [0u8; 16];
    for (k, p) in px.iter().enumerate() {
        out[4 * k..4 * k + 4].copy_from_slice(&p.to_le_bytes());
    }
    out
}

/// Writes `src` into the mapped staging range `dst`, as is or (`expand`: RGB8, RGB16) with a
/// fourth, zero sample per pixel, in one pass.
fn fill_staging(dst: wgpu::WriteOnly<'_, [u8]>, src: &[u8], format: PixelFormat, expand: bool) {
    if !expand {
        let mut dst = dst;
        dst.copy_from_slice(src);
        return;
    }
    if format == PixelFormat::Rgb16 {
        let (chunks, _) = dst.into_chunks::<8>();
        chunks.write_iter(
            src.chunks_exact(6)
                .map(|p| [p[0], p[1], p[2], p[3], p[4], p[5], 0, 0]),
        );
        return;
    }
    let groups = src.len() / 12;
    let (head, rest) = dst.split_at(groups * 16);
    let (chunks, _) = head.into_chunks::<16>();
    chunks.write_iter(src.chunks_exact(12).map(expand4));
    rest.write_iter(
        src[groups * 12..]
            .chunks_exact(3)
            .flat_map(|p| [p[0], p[1], p[2], 0]),
    );
}

/// What a band of `format` pixels costs the kernel.
fn tile_cost(format: PixelFormat) -> TileCost {
    TileCost {
        src_pixel_bytes: texture_bytes_per_pixel(format) as u64,
        src_tail_bytes: SRC_TAIL_BYTES,
        out_pixel_bytes: format.bytes_per_pixel() as u64,
        out_pixel_group: GROUP_PIXELS,
    }
}

/// Whether a warper with `limits` holds `map` on frames of `format` ([`super::DeviceFit::check`]).
pub(crate) fn check_fits(map: &WarpMap, format: PixelFormat, limits: &TileLimits) -> Result<()> {
    tiles::plan(map, &tile_cost(format), limits).map(|_| ())
}

/// Splits a frame into bands whose input and output each fit in `max_binding` bytes.
pub fn plan_tiles(map: &WarpMap, format: PixelFormat, max_binding: u64) -> Result<Vec<Tile>> {
    let limits = TileLimits {
        max_binding_bytes: max_binding,
        max_src_rows: u32::MAX,
    };
    tiles::plan(map, &tile_cost(format), &limits)
}

/// Buffers for one frame in flight.
struct Slot {
    src: wgpu::Texture,
    shape: InputShape,
    /// Host-writable staging for the input (mapped, filled, unmapped, then copied into `src`).
    staging: wgpu::Buffer,
    /// Texture rows the next dispatch must copy from `staging` into `src`.
    staged_rows: u32,
    dst: wgpu::Buffer,
    readback: wgpu::Buffer,
    params: wgpu::Buffer,
    bind: wgpu::BindGroup,
    /// Output bytes of the work last submitted in this slot, and where they go in the frame.
    pending: Option<Pending>,
}

#[derive(Debug, Clone)]
struct Pending {
    submission: wgpu::SubmissionIndex,
    bytes: u64,
    frame_offset: usize,
}

/// How [`GpuWarper`] holds a frame's input rows on the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InputLayout {
    /// One texel per pixel, read with `textureGather`, where the frame's width fits the adapter's
    /// largest texture; else [`InputLayout::Words`].
    #[default]
    Auto,
    /// Always the rows' bytes as words, [`TEXTURE_ROW_WORDS`] a texture row (the layout of frames
    /// wider than the adapter's largest texture).
    Words,
}

/// Configuration of [`GpuWarper`]; the default uses the device's limits and picks the layout per
/// frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GpuWarperOptions {
    /// Largest storage binding the warper uses, bytes, which sets the bands frames are split into.
    /// `None` (default): what the device allows; a cap is never raised above that, nor taken below
    /// 256 bytes.
    pub max_binding_bytes: Option<u64>,
    /// How the input rows are held.
    pub input_layout: InputLayout,
    /// Warps a frame the device cannot hold even one output row of ([`Error::DeviceLimit`]: a
    /// 16-bit frame wider than the largest texture, turned by the levelling) with the CPU twin
    /// instead of refusing it, counted in [`GpuWarper::cpu_frames`]. Off by default: a caller that
    /// asked for the GPU gets the error.
    pub cpu_fallback: bool,
}

/// Warps frames on a borrowed device, reusing buffers and pipelines from frame to frame.
pub struct GpuWarper {
    device: wgpu::Device,
    queue: wgpu::Queue,
    kernel: WarpKernel,
    max_binding: u64,
    max_groups: u32,
    slots: Vec<Slot>,
    dst_capacity: u64,
    /// Largest texture side the adapter allows.
    max_texture_side: u32,
    /// How the input rows are held.
    input_layout: InputLayout,
    /// Reused tile plan and its work stack.
    tiles: Vec<Tile>,
    tile_stack: Vec<(u32, u32)>,
    /// Mapping state shared with wgpu's map callbacks: 0 waiting, 1 mapped, 2 failed.
    map_state: Arc<AtomicU8>,
    /// The output storage buffer is mapped directly (device created with
    /// `MAPPABLE_PRIMARY_BUFFERS`): no copy into a separate readback buffer.
    unified: bool,
    /// Frames over the device's limits go to the CPU twin ([`GpuWarperOptions::cpu_fallback`]).
    cpu_fallback: bool,
    /// How many frames the CPU twin warped for that reason.
    cpu_frames: u64,
}

/// Buffers in flight for overlapping upload and compute.
const SLOTS: usize = 2;

impl GpuWarper {
    /// Creates the kernel on the caller's device (cloned handles; the caller keeps theirs), with
    /// the default options.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Result<Self> {
        Self::with_options(device, queue, GpuWarperOptions::default())
    }

    /// Creates the kernel on the caller's device (cloned handles; the caller keeps theirs),
    /// configured by `options`.
    pub fn with_options(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        options: GpuWarperOptions,
    ) -> Result<Self> {
        let limits = device.limits();
        let device_max = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size)
            .min((limits.max_texture_dimension_2d as u64 - 1) * TEXTURE_ROW_BYTES);
        let max_binding = options
            .max_binding_bytes
            .map_or(device_max, |b| device_max.min(b.max(MIN_BINDING_BYTES)));
        Ok(GpuWarper {
            device: device.clone(),
            queue: queue.clone(),
            kernel: WarpKernel::new(device)?,
            max_binding,
            max_groups: limits.max_compute_workgroups_per_dimension,
            slots: Vec::new(),
            dst_capacity: 0,
            max_texture_side: limits.max_texture_dimension_2d,
            input_layout: options.input_layout,
            tiles: Vec::new(),
            tile_stack: Vec::new(),
            map_state: Arc::new(AtomicU8::new(0)),
            unified: device
                .features()
                .contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS),
            cpu_fallback: options.cpu_fallback,
            cpu_frames: 0,
        })
    }

    /// Whether frames over the device's limits go to the CPU twin
    /// ([`GpuWarperOptions::cpu_fallback`]).
    pub fn set_cpu_fallback(&mut self, on: bool) {
        self.cpu_fallback = on;
    }

    /// How many frames the CPU twin warped because the device could not hold them (with
    /// [`GpuWarperOptions::cpu_fallback`]), since this warper was made.
    pub fn cpu_frames(&self) -> u64 {
        self.cpu_frames
    }

    /// The limits this warper refuses frames by: none with [`GpuWarperOptions::cpu_fallback`].
    pub fn device_fit(&self) -> super::DeviceFit {
        if self.cpu_fallback {
            super::DeviceFit::default()
        } else {
            super::DeviceFit::within(self.tile_limits())
        }
    }

    /// Whether `planned` failed on the device's limits and the CPU twin takes the frame instead
    /// (counting it); any other outcome is left to the caller.
    fn falls_back(&mut self, planned: &Result<()>) -> bool {
        let over = self.cpu_fallback && matches!(planned, Err(Error::DeviceLimit(_)));
        self.cpu_frames += u64::from(over);
        over
    }

    /// Whether frames `width` pixels wide use the image layout (`textureGather`).
    pub fn uses_image_layout(&self, width: u32) -> bool {
        self.input_layout == InputLayout::Auto && width <= self.max_texture_side
    }

    /// What a band may take on this device: the binding size, and input rows below the largest
    /// texture side.
    fn tile_limits(&self) -> TileLimits {
        TileLimits {
            max_binding_bytes: self.max_binding,
            max_src_rows: self.max_texture_side.saturating_sub(1),
        }
    }

    /// The tiles a frame is processed in on this device.
    pub fn plan(&self, map: &WarpMap, format: PixelFormat) -> Result<Vec<Tile>> {
        tiles::plan(map, &tile_cost(format), &self.tile_limits())
    }

    /// Whether the output buffer is mapped directly (shared-memory adapters) instead of copied to a
    /// readback buffer.
    pub fn maps_directly(&self) -> bool {
        self.unified
    }

    /// The largest storage binding the warper will use, bytes.
    pub fn max_binding(&self) -> u64 {
        self.max_binding
    }

    /// How a tile's input sits in the texture, and its output bytes.
    fn tile_shape(&self, map: &WarpMap, format: PixelFormat, tile: &Tile) -> (InputShape, u64) {
        let tbpp = texture_bytes_per_pixel(format) as u64;
        let w = map.src_size.0;
        let shape = if self.uses_image_layout(w) {
            InputShape {
                image_layout: true,
                width: w,
                format: texel_format(format),
                pitch: (w as u64 * tbpp).next_multiple_of(256),
                rows: tile.src_rows,
            }
        } else {
            // One spare texture row: the kernel reads pixels as runs of up to three words.
            InputShape {
                image_layout: false,
                width: TEXTURE_ROW_WORDS,
                format: wgpu::TextureFormat::R32Uint,
                pitch: TEXTURE_ROW_BYTES,
                rows: (tile.src_rows as u64 * w as u64 * tbpp).div_ceil(TEXTURE_ROW_BYTES) as u32
                    + 1,
            }
        };
        let pixels = tile.out_rows as u64 * map.out_size.0 as u64;
        (
            shape,
            pixels.div_ceil(GROUP_PIXELS) * GROUP_PIXELS * format.bytes_per_pixel() as u64,
        )
    }

    fn fits(&self, (shape, dst_bytes): (InputShape, u64)) -> bool {
        self.slots.first().is_some_and(|s| {
            s.shape.image_layout == shape.image_layout
                && s.shape.width == shape.width
                && s.shape.format == shape.format
                && s.shape.rows >= shape.rows
        }) && dst_bytes <= self.dst_capacity
    }

    fn ensure_buffers(&mut self, shape: InputShape, dst_bytes: u64) -> Result<()> {
        if self.fits((shape, dst_bytes)) {
            return Ok(());
        }
        if self.slots.iter().any(|s| s.pending.is_some()) {
            return Err(Error::Gpu(
                "buffers cannot grow while a frame is in flight".into(),
            ));
        }
        // Keep the rows already allocated when only the row count grows.
        let mut shape = shape;
        if let Some(old) = self.slots.first().map(|s| s.shape) {
            if (old.image_layout, old.width, old.format)
                == (shape.image_layout, shape.width, shape.format)
            {
                shape.rows = shape.rows.max(old.rows);
            }
        }
        let dst_cap = dst_bytes.max(self.dst_capacity).next_multiple_of(256);
        let device = self.device.clone();
        let layout = &self.kernel.layout;
        let unified = self.unified;
        let dst_usage = if unified {
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::MAP_READ
        } else {
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC
        };
        let slots = checked(&device, "allocating warp buffers", || {
            (0..SLOTS)
                .map(|i| {
                    let buf = |label: &str, size: u64, usage| {
                        device.create_buffer(&wgpu::BufferDescriptor {
                            label: Some(label),
                            size,
                            usage,
                            mapped_at_creation: false,
                        })
                    };
                    // The input: one texel per pixel (image layout) or its bytes as words.
                    let src = device.create_texture(&wgpu::TextureDescriptor {
                        label: Some("warp src"),
                        size: wgpu::Extent3d {
                            width: shape.width,
                            height: shape.rows,
                            depth_or_array_layers: 1,
                        },
                        mip_level_count: 1,
                        sample_count: 1,
                        dimension: wgpu::TextureDimension::D2,
                        format: shape.format,
                        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                        view_formats: &[],
                    });
                    let src_view = src.create_view(&wgpu::TextureViewDescriptor::default());
                    let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
                        label: Some("warp gather"),
                        ..Default::default()
                    });
                    let staging = buf(
                        "warp staging",
                        shape.rows as u64 * shape.pitch,
                        wgpu::BufferUsages::MAP_WRITE | wgpu::BufferUsages::COPY_SRC,
                    );
                    let dst = buf("warp dst", dst_cap, dst_usage);
                    let readback = if unified {
                        dst.clone()
                    } else {
                        buf(
                            "warp readback",
                            dst_cap,
                            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                        )
                    };
                    let params = buf(
                        "warp params",
                        size_of::<Params>() as u64,
                        wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                    );
                    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: Some(if i == 0 { "warp slot 0" } else { "warp slot 1" }),
                        layout,
                        entries: &[
                            wgpu::BindGroupEntry {
                                binding: 0,
                                resource: params.as_entire_binding(),
                            },
                            wgpu::BindGroupEntry {
                                binding: 1,
                                resource: wgpu::BindingResource::TextureView(&src_view),
                            },
                            wgpu::BindGroupEntry {
                                binding: 2,
                                resource: dst.as_entire_binding(),
                            },
                            wgpu::BindGroupEntry {
                                binding: 3,
                                resource: wgpu::BindingResource::Sampler(&sampler),
                            },
                        ],
                    });
                    Slot {
                        src,
                        shape,
                        staging,
                        staged_rows: 0,
                        dst,
                        readback,
                        params,
                        bind,
                        pending: None,
                    }
                })
                .collect::<Vec<_>>()
        })?;
        self.slots = slots;
        self.dst_capacity = dst_cap;
        Ok(())
    }

    fn params(map: &WarpMap, tile: &Tile, pixels: u64, texture: (u32, u32)) -> Params {
        let inv = map.inverse.map(|v| v as f32);
        let row = |i: usize| Vec4::new(inv[(i, 0)], inv[(i, 1)], inv[(i, 2)], 0.0).to_array();
        let (cam, dist, coef) = match map.lens {
            Some(m) => {
                let c = m.kernel_coefficients().map(|v| v as f32);
                (
                    [m.fx as f32, m.fy as f32, m.cx as f32, m.cy as f32],
                    [
                        (1.0 / m.fx) as f32,
                        (1.0 / m.fy) as f32,
                        c[0],
                        m.max_r2.min(f32::MAX as f64) as f32,
                    ],
                    c,
                )
            }
            // lambda = 0 with unit focal lengths: the kernel's division step is exactly the identity.
            None => ([1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, f32::MAX], [0.0; 8]),
        };
        Params {
            h0: row(0),
            h1: row(1),
            h2: row(2),
            cam,
            dist,
            coef0: [coef[0], coef[1], coef[2], coef[3]],
            coef1: [coef[4], coef[5], coef[6], coef[7]],
            src: [map.src_size.0, map.src_size.1, tile.src_row0, tile.src_rows],
            dst: [
                map.out_size.0,
                map.out_size.1,
                tile.out_row0 * map.out_size.0,
                pixels as u32,
            ],
            texel: [
                1.0 / texture.0 as f32,
                1.0 / texture.1 as f32,
                (map.src_size.0 - 1) as f32,
                (map.src_size.1 - 1) as f32,
            ],
        }
    }

    /// Stage 1 (upload): writes the tile's input rows (RGB expanded to four or eight bytes a pixel)
    /// straight into slot `slot`'s mapped staging buffer, and its parameters; the copy into the
    /// texture is recorded with the dispatch.
    pub fn upload<'a>(
        &mut self,
        slot: usize,
        map: &WarpMap,
        src: impl Into<ImageView<'a>>,
        tile: &Tile,
    ) -> Result<()> {
        let src = src.into();
        let row_bytes = src.width as usize * src.format.bytes_per_pixel() as usize;
        let start = tile.src_row0 as usize * row_bytes;
        let len = tile.src_rows as usize * row_bytes;
        let pixels = tile.out_rows as u64 * map.out_size.0 as u64;
        let (shape, dst_bytes) = self.tile_shape(map, src.format, tile);
        self.ensure_buffers(shape, dst_bytes)?;
        let data = &src.data[start..start + len];
        let expand = texture_bytes_per_pixel(src.format) != src.format.bytes_per_pixel();
        let staged = shape.rows as u64 * shape.pitch;
        let s = &mut self.slots[slot % SLOTS];
        let slice = s.staging.slice(0..staged);
        map_for_writing(&self.device, &self.map_state, &slice)?;
        {
            let mut view = slice
                .get_mapped_range_mut()
                .map_err(|e| Error::Gpu(e.to_string()))?;
            let mut rest = view.slice(..);
            if shape.image_layout {
                // Row by row at the texture's pitch (padding bytes are never read).
                let used = src.width as usize * texture_bytes_per_pixel(src.format) as usize;
                for row in data.chunks_exact(row_bytes) {
                    let (mut line, tail) = rest.split_at(shape.pitch as usize);
                    fill_staging(line.slice(..used), row, src.format, expand);
                    rest = tail;
                }
            } else {
                let texture_len = len / src.format.bytes_per_pixel() as usize
                    * texture_bytes_per_pixel(src.format) as usize;
                let (body, mut tail) = rest.split_at(texture_len);
                fill_staging(body, data, src.format, expand);
                tail.fill(0);
            }
        }
        s.staging.unmap();
        s.staged_rows = shape.rows;
        let params = Self::params(map, tile, pixels, (s.shape.width, s.shape.rows));
        self.queue
            .write_buffer(&s.params, 0, bytemuck::bytes_of(&params));
        Ok(())
    }

    /// Stage 2 (kernel): dispatches the warp in slot `slot` and queues the copy to its readback
    /// buffer; returns without waiting.
    pub fn dispatch(
        &mut self,
        slot: usize,
        format: PixelFormat,
        map: &WarpMap,
        tile: &Tile,
    ) -> Result<()> {
        let image_layout = self.uses_image_layout(map.src_size.0);
        let model = map.lens.map_or(crate::warp::MODEL_DIVISION, |l| l.kind());
        let pipeline = self
            .kernel
            .pipeline(&self.device, format, image_layout, model)?;
        let bpp = format.bytes_per_pixel() as u64;
        let pixels = tile.out_rows as u64 * map.out_size.0 as u64;
        let bytes = pixels.div_ceil(GROUP_PIXELS) * GROUP_PIXELS * bpp;
        let invocations = pixels.div_ceil(GROUP_PIXELS);
        let groups = invocations.div_ceil(WORKGROUP_SIZE as u64);
        let gx = groups.min(self.max_groups as u64).max(1) as u32;
        let gy = groups.div_ceil(gx as u64) as u32;
        let device = self.device.clone();
        let unified = self.unified;
        let s = &mut self.slots[slot % SLOTS];
        let index = checked(&device, "running the warp kernel", || {
            let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("warp"),
            });
            if s.staged_rows > 0 {
                enc.copy_buffer_to_texture(
                    wgpu::TexelCopyBufferInfo {
                        buffer: &s.staging,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: 0,
                            bytes_per_row: Some(s.shape.pitch as u32),
                            rows_per_image: None,
                        },
                    },
                    wgpu::TexelCopyTextureInfo {
                        texture: &s.src,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    wgpu::Extent3d {
                        width: s.shape.width,
                        height: s.staged_rows,
                        depth_or_array_layers: 1,
                    },
                );
                s.staged_rows = 0;
            }
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("warp"),
                    timestamp_writes: None,
                });
                pass.set_pipeline(&pipeline);
                pass.set_bind_group(0, &s.bind, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
            }
            if !unified {
                enc.copy_buffer_to_buffer(&s.dst, 0, &s.readback, 0, bytes);
            }
            self.queue.submit([enc.finish()])
        })?;
        s.pending = Some(Pending {
            submission: index,
            bytes,
            frame_offset: (tile.out_row0 as u64 * map.out_size.0 as u64 * bpp) as usize,
        });
        Ok(())
    }

    /// Stage 3 (readback): waits for slot `slot`'s work and copies its rows into `dst`.
    pub fn readback(&mut self, slot: usize, dst: &mut Image) -> Result<()> {
        self.readback_into(slot, &mut dst.data)
    }

    /// [`GpuWarper::readback`] into a frame's samples.
    fn readback_into(&mut self, slot: usize, dst: &mut [u8]) -> Result<()> {
        let Some(s) = self.slots.get_mut(slot % SLOTS) else {
            return Ok(());
        };
        let Some(p) = s.pending.take() else {
            return Ok(());
        };
        let submission = p.submission;
        let slice = s.readback.slice(0..p.bytes);
        map_for_reading(&self.device, &self.map_state, &slice, submission)?;
        {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("mapping the readback buffer: {e}")))?;
            let end = (p.frame_offset + p.bytes as usize).min(dst.len());
            let n = end - p.frame_offset;
            dst[p.frame_offset..end].copy_from_slice(&view[..n]);
        }
        s.readback.unmap();
        Ok(())
    }

    /// Warps one frame into `dst` (resized to the map's output, the input's pixel type).
    pub fn warp_into<'a>(
        &mut self,
        map: &WarpMap,
        src: impl Into<ImageView<'a>>,
        dst: &mut Image,
    ) -> Result<()> {
        let src = src.into();
        map.shape_output(&src, dst)?;
        self.warp_view(map, src, dst.view_mut())
    }

    /// Warps one frame into a caller's buffer `dst`, which must already be the map's output size
    /// with the input's pixel type ([`WarpMap::check_output`]).
    pub fn warp_view<'a>(
        &mut self,
        map: &WarpMap,
        src: impl Into<ImageView<'a>>,
        dst: ImageViewMut<'_>,
    ) -> Result<()> {
        let src = src.into();
        map.check_output(&src, &dst)?;
        let mut tiles = std::mem::take(&mut self.tiles);
        let planned = tiles::plan_into(
            map,
            &tile_cost(src.format),
            &self.tile_limits(),
            &mut tiles,
            &mut self.tile_stack,
        );
        if self.falls_back(&planned) {
            self.tiles = tiles;
            return super::warp_cpu_view(map, src, dst);
        }
        let result = planned.and_then(|()| self.warp_tiles(map, src, dst.data, &tiles));
        self.tiles = tiles;
        result
    }

    fn warp_tiles(
        &mut self,
        map: &WarpMap,
        src: ImageView<'_>,
        dst: &mut [u8],
        tiles: &[Tile],
    ) -> Result<()> {
        // Size the buffers for the largest band up front: they cannot grow with bands in flight.
        let Some(first) = tiles.first() else {
            return Ok(());
        };
        let (mut need, mut need_dst) = self.tile_shape(map, src.format, first);
        for t in tiles {
            let (a, b) = self.tile_shape(map, src.format, t);
            need.rows = need.rows.max(a.rows);
            need_dst = need_dst.max(b);
        }
        self.ensure_buffers(need, need_dst)?;
        for (i, tile) in tiles.iter().enumerate() {
            let slot = i % SLOTS;
            // Finish the previous use of this slot before overwriting its buffers.
            self.readback_into(slot, dst)?;
            self.upload(slot, map, src, tile)?;
            self.dispatch(slot, src.format, map, tile)?;
        }
        for slot in 0..SLOTS {
            self.readback_into(slot, dst)?;
        }
        Ok(())
    }

    /// Warps one frame into a new image.
    pub fn warp<'a>(&mut self, map: &WarpMap, src: impl Into<ImageView<'a>>) -> Result<Image> {
        let src = src.into();
        let mut dst = Image::new(0, 0, src.format);
        self.warp_into(map, src, &mut dst)?;
        Ok(dst)
    }

    /// Warps a stream of frames as [`GpuWarper::warp_stream_into`] does, into two buffers reused
    /// from frame to frame; `sink` borrows each levelled frame.
    pub fn warp_stream<I, T, F>(&mut self, frames: I, mut sink: F) -> Result<()>
    where
        I: IntoIterator<Item = (WarpMap, T)>,
        T: std::borrow::Borrow<Image>,
        F: FnMut(usize, T, &Image) -> Result<()>,
    {
        let spares = super::Spares::default();
        self.warp_stream_into(
            frames,
            || Ok(spares.take()),
            |i, frame, out| spares.lend(out, |out| sink(i, frame, out)),
        )
    }

    /// Warps a stream of frames, handing each result to `sink` in order. While frame n is computed,
    /// frame n+1 is uploaded. `frames` yields `(map, frame)`, pulled one at a time (a frame may be
    /// owned: at most two are held, the one in flight and the next); each levelled frame is read
    /// back into a buffer from `buffer` (reshaped to the map's output) and `sink` gets `(index,
    /// frame, levelled)` as soon as it is read back, the frame handed back for reuse. At most two
    /// buffers are out at once.
    pub fn warp_stream_into<I, T, B, F>(
        &mut self,
        frames: I,
        mut buffer: B,
        mut sink: F,
    ) -> Result<()>
    where
        I: IntoIterator<Item = (WarpMap, T)>,
        T: std::borrow::Borrow<Image>,
        B: FnMut() -> Result<Image>,
        F: FnMut(usize, T, Image) -> Result<()>,
    {
        // The frame in flight: its index, what the caller handed in and the buffer it is read into.
        let mut in_flight: Option<(usize, T, Image)> = None;
        for (n, (map, frame)) in frames.into_iter().enumerate() {
            let src: &Image = frame.borrow();
            map.check_input(src)?;
            let limits = self.tile_limits();
            let planned = tiles::plan_into(
                &map,
                &tile_cost(src.format),
                &limits,
                &mut self.tiles,
                &mut self.tile_stack,
            );
            if self.falls_back(&planned) {
                // In order: the frame in flight is handed out before this one.
                if let Some((prev, f, mut out)) = in_flight.take() {
                    self.readback(prev % SLOTS, &mut out)?;
                    sink(prev, f, out)?;
                }
                let mut out = buffer()?;
                super::warp_cpu_into(&map, src, &mut out)?;
                sink(n, frame, out)?;
                continue;
            }
            planned?;
            let single = (self.tiles.len() == 1).then(|| self.tiles[0]);
            let slot = n % SLOTS;
            if single.is_some_and(|t| !self.fits(self.tile_shape(&map, src.format, &t))) {
                // The buffers must grow: finish the frame in flight first.
                if let Some((prev, f, mut out)) = in_flight.take() {
                    self.readback(prev % SLOTS, &mut out)?;
                    sink(prev, f, out)?;
                }
            }
            if let Some(tile) = single {
                let mut out = buffer()?;
                out.try_reshape(map.out_size.0, map.out_size.1, src.format)?;
                self.upload(slot, &map, src, &tile)?;
                self.dispatch(slot, src.format, &map, &tile)?;
                if let Some((prev, f, mut prev_out)) = in_flight.replace((n, frame, out)) {
                    self.readback(prev % SLOTS, &mut prev_out)?;
                    sink(prev, f, prev_out)?;
                }
            } else {
                if let Some((prev, f, mut out)) = in_flight.take() {
                    self.readback(prev % SLOTS, &mut out)?;
                    sink(prev, f, out)?;
                }
                let mut out = buffer()?;
                self.warp_into(&map, frame.borrow(), &mut out)?;
                sink(n, frame, out)?;
            }
        }
        if let Some((prev, f, mut out)) = in_flight {
            self.readback(prev % SLOTS, &mut out)?;
            sink(prev, f, out)?;
        }
        Ok(())
    }
}

/// Maps `slice` for writing (its last use must have been submitted) and waits for the mapping.
fn map_for_writing(
    device: &wgpu::Device,
    state: &Arc<AtomicU8>,
    slice: &wgpu::BufferSlice<'_>,
) -> Result<()> {
    state.store(0, Ordering::SeqCst);
    let flag = state.clone();
    slice.map_async(wgpu::MapMode::Write, move |r| {
        flag.store(if r.is_ok() { 1 } else { 2 }, Ordering::SeqCst)
    });
    loop {
        match state.load(Ordering::SeqCst) {
            1 => return Ok(()),
            2 => return Err(Error::Gpu("a staging buffer could not be mapped".into())),
            _ => {
                device.poll(wgpu::PollType::wait_indefinitely())?;
            }
        }
    }
}

/// Maps `slice` for reading once `submission` has finished, and waits for the mapping.
pub(crate) fn map_for_reading(
    device: &wgpu::Device,
    state: &Arc<AtomicU8>,
    slice: &wgpu::BufferSlice<'_>,
    submission: wgpu::SubmissionIndex,
) -> Result<()> {
    state.store(0, Ordering::SeqCst);
    let flag = state.clone();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        flag.store(if r.is_ok() { 1 } else { 2 }, Ordering::SeqCst)
    });
    device.poll(wgpu::PollType::Wait {
        submission_index: Some(submission),
        timeout: None,
    })?;
    loop {
        match state.load(Ordering::SeqCst) {
            1 => return Ok(()),
            2 => return Err(Error::Gpu("a buffer could not be mapped".into())),
            _ => {
                device.poll(wgpu::PollType::Poll)?;
                std::thread::yield_now();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::image::MAX_IMAGE_SIDE;
    use crate::warp::MAX_OUTPUT_PIXELS;

    /// `row_of` in `shaders/warp.wgsl`, in the same f32 and wrapping u32 operations.
    fn row_of(i: u32, w: u32) -> u32 {
        let mut q = (i as f32 * (1.0 / w as f32)) as u32;
        if q.wrapping_mul(w) > i {
            q -= 1;
        }
        if (q + 1).wrapping_mul(w) <= i {
            q += 1;
        }
        q
    }

    /// The kernel's division-free row index equals `i / w` wherever a frame can put it: every
    /// width near the sides' limits and awkward primes, indices at row ends and starts up to the
    /// largest output frame.
    #[test]
    fn the_kernels_row_index_is_the_exact_quotient() {
        let widths = [
            1,
            2,
            3,
            7,
            1023,
            4090,
            4091,
            65521,
            MAX_IMAGE_SIDE - 1,
            MAX_IMAGE_SIDE,
        ];
        for w in widths {
            let rows = (MAX_OUTPUT_PIXELS / w as u64).min(MAX_IMAGE_SIDE as u64) as u32;
            let step = (rows / 4096).max(1);
            for r in (0..rows).step_by(step as usize).chain([rows - 1]) {
                for i in [r * w, r * w + w / 2, r * w + w - 1] {
                    assert_eq!(row_of(i, w), i / w, "pixel {i} of width {w}");
                }
            }
        }
    }
}
