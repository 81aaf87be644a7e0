//! The detection kernels on the GPU: `shaders/gradient.wgsl` (Sobel gradients and the edge test,
//! appending edge pixels to a list) and `shaders/hough.wgsl` (voting with atomics, dispatched
//! indirectly over that list). One struct holds the pipelines, created once, and buffers that grow to
//! the largest frame seen and are reused after that. Frames whose band buffers would exceed the
//! adapter's largest storage binding (or [`GpuDetectorOptions::max_binding_bytes`]) are processed in
//! bands of rows; the accumulator stays on the GPU across bands and is read back once.
//!
//! Both shaders are compiled with `shaders/detect_params.wgsl` (the parameter block, the Rust twin of
//! [`HoughParams`], and the shared constants) prepended: [`GRADIENT_WGSL`] and [`HOUGH_WGSL`] are the
//! sources exactly as compiled.

use std::sync::atomic::AtomicU8;
use std::sync::Arc;

use super::edgemap::{EdgeMap, NODE_FLOATS};
use super::gradient::ORIENTATION_HALF_ROWS;
use super::hough::HoughParams;
use crate::error::{Error, Result};
use crate::gpu::checked;
use crate::gpu::layout::{bind_group_layout, BindingKind};
use crate::warp::gpu::map_for_reading;

/// The gradient / edge shader as compiled: `shaders/detect_params.wgsl`, then
/// `shaders/gradient.wgsl` (entry points `main` and `dispatch_args`).
pub const GRADIENT_WGSL: &str = concat!(
    include_str!("../../shaders/detect_params.wgsl"),
    include_str!("../../shaders/gradient.wgsl")
);
/// The voting shader as compiled: `shaders/detect_params.wgsl`, then `shaders/hough.wgsl` (entry
/// point `main`).
pub const HOUGH_WGSL: &str = concat!(
    include_str!("../../shaders/detect_params.wgsl"),
    include_str!("../../shaders/hough.wgsl")
);

/// Threads per workgroup of the `main` entry points of both shaders (`WORKGROUP_SIZE` in
/// `shaders/detect_params.wgsl`); the edge pass's grid and the voting pass's indirect dispatch are
/// sized from it.
pub const WORKGROUP_SIZE: u32 = 64;
/// Threads per workgroup of the gradient shader's `dispatch_args` (one invocation writes the
/// voting pass's indirect arguments).
pub const DISPATCH_ARGS_WORKGROUP_SIZE: u32 = 1;
/// Largest workgroup count along x of a dispatch (`MAX_GROUPS_X` in the shaders; WebGPU's
/// guaranteed minimum of `max_compute_workgroups_per_dimension`).
pub const MAX_GROUPS_X: u32 = 65535;
/// Rows each invocation of the gradient kernel's `main` handles (`STRIP_ROWS` in
/// `shaders/gradient.wgsl`): down a strip, each row loads one new row of bytes and keeps the two
/// above, and the edge pass's grid is sized from it.
pub const GRADIENT_STRIP_ROWS: u32 = 16;
/// Zero bytes before the gray rows in the gray buffer (`GRAY_PAD` in `shaders/gradient.wgsl`).
pub const GRAY_PAD: usize = 4;
/// Zero bytes after them (the last invocation of a row reads two words past its start).
const GRAY_TAIL: usize = 16;
/// Frame rows the gradient kernel reads either side of its band: the 3x3 Sobel's row, and the
/// orientation's [`ORIENTATION_HALF_ROWS`] Sobel rows beyond it.
const GRAY_HALO_ROWS: usize = ORIENTATION_HALF_ROWS + 1;
/// Bytes the band budget keeps back from the largest binding for the edge list's slack entries.
const EDGE_LIST_RESERVE_BYTES: u64 = 64;

/// Bindings of `shaders/gradient.wgsl`: the parameters, the gray rows, the edge list, its count,
/// and the voting pass's indirect dispatch arguments.
const GRADIENT_BINDINGS: [BindingKind; 5] = [
    BindingKind::Uniform,
    BindingKind::StorageRead,
    BindingKind::StorageReadWrite,
    BindingKind::StorageReadWrite,
    BindingKind::StorageReadWrite,
];
/// Bindings of `shaders/hough.wgsl`: the parameters, the edge list, the theta table, the
/// accumulator, the edge count, the gray rows (the orientation is computed there) and the edge map.
const HOUGH_BINDINGS: [BindingKind; 7] = [
    BindingKind::Uniform,
    BindingKind::StorageRead,
    BindingKind::StorageRead,
    BindingKind::StorageReadWrite,
    BindingKind::StorageRead,
    BindingKind::StorageRead,
    BindingKind::StorageRead,
];

/// Configuration of [`GpuDetector`]; the default uses the device's limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GpuDetectorOptions {
    /// Largest storage binding the kernels use, bytes: frames whose edge list would exceed it are
    /// processed in bands of rows. `None` (default): the device's `max_storage_buffer_binding_size`;
    /// a larger value is clamped to it.
    pub max_binding_bytes: Option<u64>,
}
/// Bytes per edge-list entry.
const EDGE_BYTES: u64 = 8;

struct Buffers {
    width: u32,
    band_rows: u32,
    cells: u64,
    table_len: u64,
    /// Nodes the edge-map buffer holds, and the id of the map in it (0: none yet).
    map_nodes: u64,
    map_id: u64,
    params: wgpu::Buffer,
    gray: wgpu::Buffer,
    edges: wgpu::Buffer,
    count: wgpu::Buffer,
    dispatch: wgpu::Buffer,
    table: wgpu::Buffer,
    acc: wgpu::Buffer,
    edge_map: wgpu::Buffer,
    readback: wgpu::Buffer,
    grad_bind: wgpu::BindGroup,
    hough_bind: wgpu::BindGroup,
}

/// Both detection kernels on one device.
pub struct GpuDetector {
    device: wgpu::Device,
    queue: wgpu::Queue,
    grad_layout: wgpu::BindGroupLayout,
    hough_layout: wgpu::BindGroupLayout,
    edge_pipeline: wgpu::ComputePipeline,
    args_pipeline: wgpu::ComputePipeline,
    hough_pipeline: wgpu::ComputePipeline,
    buffers: Option<Buffers>,
    map_state: Arc<AtomicU8>,
    max_binding: u64,
    staging: Vec<u8>,
}

fn pipeline(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    entry_point: &str,
    layout: &wgpu::BindGroupLayout,
) -> wgpu::ComputePipeline {
    let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(entry_point),
        bind_group_layouts: &[Some(layout)],
        immediate_size: 0,
    });
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry_point),
        layout: Some(&pl),
        module,
        entry_point: Some(entry_point),
        compilation_options: Default::default(),
        cache: None,
    })
}

fn unallocated() -> Error {
    Error::Gpu("detection buffers were not allocated".into())
}

/// Workgroup grid for `invocations` (x capped at the dispatch limit).
fn grid(invocations: u64) -> (u32, u32) {
    let groups = invocations.div_ceil(WORKGROUP_SIZE as u64).max(1);
    let x = groups.min(MAX_GROUPS_X as u64) as u32;
    (x, groups.div_ceil(x as u64) as u32)
}

/// Edge-list capacity of a band: the edge test keeps at most every other pixel of a row.
fn edge_capacity(width: u32, rows: u32) -> u64 {
    width.div_ceil(2) as u64 * rows as u64 + 4
}

impl GpuDetector {
    /// Compiles the kernels on the caller's device, with the default options.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Result<Self> {
        Self::with_options(device, queue, GpuDetectorOptions::default())
    }

    /// Compiles the kernels on the caller's device, configured by `options`.
    pub fn with_options(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        options: GpuDetectorOptions,
    ) -> Result<Self> {
        let made = checked(device, "creating the detection kernels", || {
            let grad_layout = bind_group_layout(device, "gradient", &GRADIENT_BINDINGS);
            let hough_layout = bind_group_layout(device, "hough", &HOUGH_BINDINGS);
            let module = |label, source: &str| {
                device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(label),
                    source: wgpu::ShaderSource::Wgsl(source.into()),
                })
            };
            let grad = module("gradient.wgsl", GRADIENT_WGSL);
            let hough = module("hough.wgsl", HOUGH_WGSL);
            let edge = pipeline(device, &grad, "main", &grad_layout);
            let args = pipeline(device, &grad, "dispatch_args", &grad_layout);
            let vote = pipeline(device, &hough, "main", &hough_layout);
            (grad_layout, hough_layout, edge, args, vote)
        })?;
        let (grad_layout, hough_layout, edge_pipeline, args_pipeline, hough_pipeline) = made;
        let device_max = device.limits().max_storage_buffer_binding_size;
        let max_binding = options
            .max_binding_bytes
            .map_or(device_max, |b| b.min(device_max));
        Ok(GpuDetector {
            device: device.clone(),
            queue: queue.clone(),
            grad_layout,
            hough_layout,
            edge_pipeline,
            args_pipeline,
            hough_pipeline,
            buffers: None,
            map_state: Arc::new(AtomicU8::new(0)),
            max_binding,
            staging: Vec::new(),
        })
    }

    /// Rows per band for a frame `width` wide: the edge list (the largest band buffer) must fit one
    /// binding.
    pub fn band_rows(&self, width: u32, height: u32) -> u32 {
        let per_row = width.div_ceil(2) as u64 * EDGE_BYTES;
        ((self.max_binding.saturating_sub(EDGE_LIST_RESERVE_BYTES) / per_row) as u32)
            .clamp(1, height.max(1))
    }

    fn ensure(
        &mut self,
        width: u32,
        height: u32,
        cells: u64,
        table_len: u64,
        map_nodes: u64,
    ) -> Result<()> {
        let band_rows = self.band_rows(width, height);
        if let Some(b) = &self.buffers {
            if b.width == width
                && b.band_rows >= band_rows.min(height)
                && b.cells >= cells
                && b.table_len >= table_len
                && b.map_nodes >= map_nodes
            {
                return Ok(());
            }
        }
        let device = self.device.clone();
        let cells = cells.max(1);
        let table_len = table_len.max(1);
        let map_nodes = map_nodes.max(1);
        let buffers = checked(&device, "allocating detection buffers", || {
            let buf = |label: &str, size: u64, usage| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: size.next_multiple_of(4),
                    usage,
                    mapped_at_creation: false,
                })
            };
            use wgpu::BufferUsages as U;
            let params = buf(
                "detect params",
                size_of::<HoughParams>() as u64,
                U::UNIFORM | U::COPY_DST,
            );
            let gray_bytes = (GRAY_PAD
                + width as usize * (band_rows as usize + 2 * GRAY_HALO_ROWS)
                + GRAY_TAIL) as u64;
            let gray = buf("detect gray", gray_bytes, U::STORAGE | U::COPY_DST);
            let edge_bytes = edge_capacity(width, band_rows) * EDGE_BYTES;
            let edges = buf("detect edges", edge_bytes, U::STORAGE | U::COPY_SRC);
            let count = buf(
                "detect edge count",
                16,
                U::STORAGE | U::COPY_DST | U::COPY_SRC,
            );
            let dispatch = buf("detect vote dispatch", 16, U::STORAGE | U::INDIRECT);
            let table = buf(
                "detect theta table",
                table_len * 8,
                U::STORAGE | U::COPY_DST,
            );
            let acc = buf(
                "detect accumulator",
                cells * 4,
                U::STORAGE | U::COPY_SRC | U::COPY_DST,
            );
            let edge_map = buf(
                "detect edge map",
                map_nodes * NODE_FLOATS as u64 * 4,
                U::STORAGE | U::COPY_DST,
            );
            let readback = buf(
                "detect readback",
                (cells * 4).max(edge_bytes + 16),
                U::MAP_READ | U::COPY_DST,
            );
            let bind = |layout, entries: &[&wgpu::Buffer]| {
                let entries: Vec<wgpu::BindGroupEntry> = entries
                    .iter()
                    .enumerate()
                    .map(|(i, b)| wgpu::BindGroupEntry {
                        binding: i as u32,
                        resource: b.as_entire_binding(),
                    })
                    .collect();
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("detect"),
                    layout,
                    entries: &entries,
                })
            };
            let grad_bind = bind(
                &self.grad_layout,
                &[&params, &gray, &edges, &count, &dispatch],
            );
            let hough_bind = bind(
                &self.hough_layout,
                &[&params, &edges, &table, &acc, &count, &gray, &edge_map],
            );
            Buffers {
                width,
                band_rows,
                cells,
                table_len,
                map_nodes,
                map_id: 0,
                params,
                gray,
                edges,
                count,
                dispatch,
                table,
                acc,
                edge_map,
                readback,
                grad_bind,
                hough_bind,
            }
        })?;
        self.buffers = Some(buffers);
        Ok(())
    }

    fn check_frame(gray: &[u8], width: u32, height: u32) -> Result<()> {
        if width < 3 || height < 3 || gray.len() != width as usize * height as usize {
            return Err(Error::invalid(
                "detection frame",
                format!(
                    "{width}x{height} with {} bytes: need a gray frame of at least 3x3",
                    gray.len()
                ),
            ));
        }
        Ok(())
    }

    /// Uploads band `[y0, y0 + rows)` (with [`GRAY_HALO_ROWS`] either side, within the frame) and its
    /// parameters, and records the edge pass; with `vote`, also the dispatch-argument and voting
    /// passes.
    #[allow(
        clippy::too_many_arguments,
        reason = "a band needs its frame, size, parameters and rows; a struct would only rename them"
    )]
    fn record_band(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        gray: &[u8],
        width: u32,
        params: &HoughParams,
        y0: u32,
        rows: u32,
        vote: bool,
    ) -> Result<()> {
        let b = self.buffers.as_ref().ok_or_else(unallocated)?;
        let w = width as usize;
        let height = gray.len() / w;
        let first = (y0 as usize).saturating_sub(GRAY_HALO_ROWS);
        let end = (y0 as usize + rows as usize + GRAY_HALO_ROWS).min(height);
        let bytes = &gray[first * w..end * w];
        self.staging.clear();
        self.staging.resize(GRAY_PAD, 0);
        self.staging.extend_from_slice(bytes);
        self.staging
            .resize((GRAY_PAD + bytes.len() + GRAY_TAIL).next_multiple_of(4), 0);
        self.queue.write_buffer(&b.gray, 0, &self.staging);
        let mut p = *params;
        p.first_row = y0;
        p.band_rows = rows;
        p.gray_first_row = first as u32;
        p.edge_capacity = edge_capacity(width, rows).min(u32::MAX as u64) as u32;
        self.queue
            .write_buffer(&b.params, 0, bytemuck::bytes_of(&p));
        encoder.clear_buffer(&b.count, 0, None);
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("edges"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &b.grad_bind, &[]);
            pass.set_pipeline(&self.edge_pipeline);
            let (gx, gy) =
                grid(width.div_ceil(4) as u64 * rows.div_ceil(GRADIENT_STRIP_ROWS) as u64);
            pass.dispatch_workgroups(gx, gy, 1);
            if vote {
                pass.set_pipeline(&self.args_pipeline);
                pass.dispatch_workgroups(1, 1, 1);
            }
        }
        if vote {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("hough"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.hough_pipeline);
            pass.set_bind_group(0, &b.hough_bind, &[]);
            pass.dispatch_workgroups_indirect(&b.dispatch, 0);
        }
        Ok(())
    }

    /// The edge pixels of rows `1..height-1` (`[x | y << 16, packed gradient]`, in no particular
    /// order): the GPU side of the gradient twin test.
    pub fn edges(
        &mut self,
        gray: &[u8],
        width: u32,
        height: u32,
        params: &HoughParams,
    ) -> Result<Vec<[u32; 2]>> {
        Self::check_frame(gray, width, height)?;
        self.ensure(width, height, 1, 1, 1)?;
        let device = self.device.clone();
        let band = self.band_rows(width, height);
        let mut out = Vec::new();
        let mut y0 = 1;
        while y0 < height - 1 {
            let rows = band.min(height - 1 - y0);
            let cap = edge_capacity(width, rows);
            let sub = checked(&device, "finding edges", || -> Result<_> {
                let mut enc = device.create_command_encoder(&Default::default());
                self.record_band(&mut enc, gray, width, params, y0, rows, false)?;
                let b = self.buffers.as_ref().ok_or_else(unallocated)?;
                enc.copy_buffer_to_buffer(&b.count, 0, &b.readback, 0, 16);
                enc.copy_buffer_to_buffer(&b.edges, 0, &b.readback, 16, cap * EDGE_BYTES);
                Ok(self.queue.submit([enc.finish()]))
            })??;
            let b = self.buffers.as_ref().ok_or_else(unallocated)?;
            let slice = b.readback.slice(0..16 + cap * EDGE_BYTES);
            map_for_reading(&self.device, &self.map_state, &slice, sub)?;
            {
                let view = slice
                    .get_mapped_range()
                    .map_err(|e| Error::Gpu(e.to_string()))?;
                let words: &[u32] = bytemuck::cast_slice(&view);
                let n = (words[0] as usize).min(cap as usize);
                out.extend(words[4..4 + 2 * n].chunks(2).map(|c| [c[0], c[1]]));
            }
            b.readback.unmap();
            y0 += rows;
        }
        Ok(out)
    }

    /// Edges and votes over the whole frame; returns the accumulator (`cells` long).
    pub fn vote(
        &mut self,
        gray: &[u8],
        width: u32,
        height: u32,
        params: &HoughParams,
        table: &[[f32; 2]],
        cells: usize,
    ) -> Result<Vec<u32>> {
        self.vote_mapped(gray, width, height, params, table, cells, None)
    }

    /// [`GpuDetector::vote`] on a raw frame whose edges `map` takes into the vote space's canvas
    /// (the GPU side of [`super::hough::vote_cpu_mapped`]); `params` must carry the map
    /// ([`HoughParams::with_map`]). The map is uploaded once and kept while it is the same.
    #[allow(
        clippy::too_many_arguments,
        reason = "vote's arguments and the map; a struct would only rename them"
    )]
    pub fn vote_mapped(
        &mut self,
        gray: &[u8],
        width: u32,
        height: u32,
        params: &HoughParams,
        table: &[[f32; 2]],
        cells: usize,
        map: Option<&EdgeMap>,
    ) -> Result<Vec<u32>> {
        if (params.mapped == 1) != map.is_some() {
            return Err(Error::invalid(
                "detection parameters",
                "the edge map and the parameters' mapped flag disagree",
            ));
        }
        Self::check_frame(gray, width, height)?;
        let acc_bytes = cells as u64 * 4;
        if acc_bytes > self.device.limits().max_storage_buffer_binding_size {
            return Err(Error::invalid(
                "Hough accumulator",
                format!(
                    "{cells} cells exceed the adapter's largest storage binding; coarsen the bins"
                ),
            ));
        }
        let map_nodes = map.map_or(0, |m| m.data.len() as u64);
        self.ensure(width, height, cells as u64, table.len() as u64, map_nodes)?;
        let device = self.device.clone();
        {
            let b = self.buffers.as_mut().ok_or_else(unallocated)?;
            if !table.is_empty() {
                self.queue
                    .write_buffer(&b.table, 0, bytemuck::cast_slice(table));
            }
            if let Some(m) = map {
                if b.map_id != m.id {
                    self.queue
                        .write_buffer(&b.edge_map, 0, bytemuck::cast_slice(&m.data));
                    b.map_id = m.id;
                }
            }
        }
        let band = self.band_rows(width, height);
        let mut y0 = 1;
        let mut first = true;
        while y0 < height - 1 {
            let rows = band.min(height - 1 - y0);
            let sub = checked(&device, "voting", || -> Result<_> {
                let mut enc = device.create_command_encoder(&Default::default());
                if first {
                    let b = self.buffers.as_ref().ok_or_else(unallocated)?;
                    enc.clear_buffer(&b.acc, 0, Some(acc_bytes.next_multiple_of(4)));
                }
                self.record_band(&mut enc, gray, width, params, y0, rows, true)?;
                Ok(self.queue.submit([enc.finish()]))
            })??;
            // Bands share the gray and edge buffers: wait before the next upload.
            self.device.poll(wgpu::PollType::Wait {
                submission_index: Some(sub),
                timeout: None,
            })?;
            first = false;
            y0 += rows;
        }
        let b = self.buffers.as_ref().ok_or_else(unallocated)?;
        let sub = checked(&device, "reading the accumulator", || {
            let mut enc = device.create_command_encoder(&Default::default());
            enc.copy_buffer_to_buffer(&b.acc, 0, &b.readback, 0, acc_bytes);
            self.queue.submit([enc.finish()])
        })?;
        let slice = b.readback.slice(0..acc_bytes);
        map_for_reading(&self.device, &self.map_state, &slice, sub)?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(e.to_string()))?;
            bytemuck::cast_slice::<u8, u32>(&view).to_vec()
        };
        b.readback.unmap();
        Ok(out)
    }
}
