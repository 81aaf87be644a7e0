//! The detection kernels on the GPU: `shaders/gradient.wgsl` (Sobel) and `shaders/hough.wgsl` (voting
//! with atomics). One struct holds both pipelines, created once, and buffers that grow to the largest
//! frame seen and are reused after that. Frames whose gradients exceed the adapter's largest storage
//! binding are processed in bands of rows; the accumulator stays on the GPU across bands and is read
//! back once.

use std::sync::atomic::AtomicU8;
use std::sync::Arc;

use bytemuck::{Pod, Zeroable};

use super::hough::HoughParams;
use crate::error::{Error, Result};
use crate::gpu::checked;
use crate::warp::gpu::map_for_reading;

/// The gradient shader.
pub const GRADIENT_WGSL: &str = include_str!("../../shaders/gradient.wgsl");
/// The voting shader.
pub const HOUGH_WGSL: &str = include_str!("../../shaders/hough.wgsl");

const WORKGROUP: u32 = 64;
const MAX_GROUPS_X: u32 = 65535;

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct GradientParams {
    size: [u32; 4],
}

struct Buffers {
    width: u32,
    band_rows: u32,
    cells: u64,
    table_len: u64,
    gray: wgpu::Buffer,
    grad: wgpu::Buffer,
    table: wgpu::Buffer,
    acc: wgpu::Buffer,
    readback: wgpu::Buffer,
    grad_params: wgpu::Buffer,
    hough_params: wgpu::Buffer,
    grad_bind: wgpu::BindGroup,
    hough_bind: wgpu::BindGroup,
}

/// Both detection kernels on one device.
pub struct GpuDetector {
    device: wgpu::Device,
    queue: wgpu::Queue,
    grad_layout: wgpu::BindGroupLayout,
    hough_layout: wgpu::BindGroupLayout,
    grad_pipeline: wgpu::ComputePipeline,
    hough_pipeline: wgpu::ComputePipeline,
    buffers: Option<Buffers>,
    map_state: Arc<AtomicU8>,
    max_binding: u64,
    staging: Vec<u8>,
}

fn entry(binding: u32, ty: wgpu::BufferBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

fn pipeline(
    device: &wgpu::Device,
    label: &str,
    source: &str,
    layout: &wgpu::BindGroupLayout,
) -> wgpu::ComputePipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(layout)],
        immediate_size: 0,
    });
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: Some(&pl),
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    })
}

fn unallocated() -> Error {
    Error::Gpu("detection buffers were not allocated".into())
}

/// Workgroup grid for `invocations` (x capped at the dispatch limit).
fn grid(invocations: u64) -> (u32, u32) {
    let groups = invocations.div_ceil(WORKGROUP as u64).max(1);
    let x = groups.min(MAX_GROUPS_X as u64) as u32;
    (x, groups.div_ceil(x as u64) as u32)
}

impl GpuDetector {
    /// Compiles both kernels on the caller's device.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Result<Self> {
        use wgpu::BufferBindingType as B;
        let (grad_layout, hough_layout, grad_pipeline, hough_pipeline) =
            checked(device, "creating the detection kernels", || {
                let grad_layout =
                    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                        label: Some("gradient"),
                        entries: &[
                            entry(0, B::Uniform),
                            entry(1, B::Storage { read_only: true }),
                            entry(2, B::Storage { read_only: false }),
                        ],
                    });
                let hough_layout =
                    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                        label: Some("hough"),
                        entries: &[
                            entry(0, B::Uniform),
                            entry(1, B::Storage { read_only: true }),
                            entry(2, B::Storage { read_only: true }),
                            entry(3, B::Storage { read_only: false }),
                        ],
                    });
                let gp = pipeline(device, "gradient.wgsl", GRADIENT_WGSL, &grad_layout);
                let hp = pipeline(device, "hough.wgsl", HOUGH_WGSL, &hough_layout);
                (grad_layout, hough_layout, gp, hp)
            })?;
        Ok(GpuDetector {
            device: device.clone(),
            queue: queue.clone(),
            grad_layout,
            hough_layout,
            grad_pipeline,
            hough_pipeline,
            buffers: None,
            map_state: Arc::new(AtomicU8::new(0)),
            max_binding: device.limits().max_storage_buffer_binding_size,
            staging: Vec::new(),
        })
    }

    /// Lowers the largest gradient binding, and with it the band height (to exercise banding).
    pub fn set_max_binding(&mut self, bytes: u64) {
        self.max_binding = bytes.min(self.device.limits().max_storage_buffer_binding_size);
        self.buffers = None;
    }

    /// Rows per band for a frame `width` wide.
    pub fn band_rows(&self, width: u32, height: u32) -> u32 {
        let per_row = width as u64 * 4;
        ((self.max_binding / per_row).saturating_sub(2) as u32).clamp(1, height.max(1))
    }

    fn ensure(&mut self, width: u32, height: u32, cells: u64, table_len: u64) -> Result<()> {
        let band_rows = self.band_rows(width, height);
        if let Some(b) = &self.buffers {
            if b.width == width
                && b.band_rows >= band_rows.min(height)
                && b.cells >= cells
                && b.table_len >= table_len
            {
                return Ok(());
            }
        }
        let device = self.device.clone();
        let cells = cells.max(1);
        let table_len = table_len.max(1);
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
            let gray = buf(
                "detect gray",
                width as u64 * (band_rows as u64 + 2),
                U::STORAGE | U::COPY_DST,
            );
            let grad = buf(
                "detect grad",
                width as u64 * band_rows as u64 * 4,
                U::STORAGE | U::COPY_SRC,
            );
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
            let readback_size = (cells * 4).max(width as u64 * band_rows as u64 * 4);
            let readback = buf("detect readback", readback_size, U::MAP_READ | U::COPY_DST);
            let grad_params = buf(
                "gradient params",
                std::mem::size_of::<GradientParams>() as u64,
                U::UNIFORM | U::COPY_DST,
            );
            let hough_params = buf(
                "hough params",
                std::mem::size_of::<HoughParams>() as u64,
                U::UNIFORM | U::COPY_DST,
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
            let grad_bind = bind(&self.grad_layout, &[&grad_params, &gray, &grad]);
            let hough_bind = bind(&self.hough_layout, &[&hough_params, &grad, &table, &acc]);
            Buffers {
                width,
                band_rows,
                cells,
                table_len,
                gray,
                grad,
                table,
                acc,
                readback,
                grad_params,
                hough_params,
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

    /// Uploads gray rows `[y0 - 1, y0 + rows + 1)` and records the gradient pass for them.
    #[allow(clippy::too_many_arguments)]
    fn record_gradient(
        queue: &wgpu::Queue,
        pipeline: &wgpu::ComputePipeline,
        b: &Buffers,
        staging: &mut Vec<u8>,
        encoder: &mut wgpu::CommandEncoder,
        gray: &[u8],
        width: u32,
        y0: u32,
        rows: u32,
    ) {
        let w = width as usize;
        let start = (y0 as usize - 1) * w;
        let bytes = &gray[start..start + (rows as usize + 2) * w];
        staging.clear();
        staging.extend_from_slice(bytes);
        staging.resize(bytes.len().next_multiple_of(4), 0);
        queue.write_buffer(&b.gray, 0, staging);
        let params = GradientParams {
            size: [width, 0, y0, rows],
        };
        queue.write_buffer(&b.grad_params, 0, bytemuck::bytes_of(&params));
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("gradient"),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &b.grad_bind, &[]);
        let (gx, gy) = grid(width as u64 * rows as u64);
        pass.dispatch_workgroups(gx, gy, 1);
    }

    /// Sobel gradients of the interior rows `1..height-1` (border rows 0), read back: the GPU side
    /// of the gradient twin test.
    pub fn gradients(&mut self, gray: &[u8], width: u32, height: u32) -> Result<Vec<u32>> {
        Self::check_frame(gray, width, height)?;
        self.ensure(width, height, 1, 1)?;
        let mut out = vec![0u32; width as usize * height as usize];
        let band = self.band_rows(width, height);
        let mut y0 = 1;
        while y0 < height - 1 {
            let rows = band.min(height - 1 - y0);
            let b = self.buffers.as_ref().ok_or_else(unallocated)?;
            let sub = checked(&self.device, "computing gradients", || {
                let mut enc = self.device.create_command_encoder(&Default::default());
                Self::record_gradient(
                    &self.queue,
                    &self.grad_pipeline,
                    b,
                    &mut self.staging,
                    &mut enc,
                    gray,
                    width,
                    y0,
                    rows,
                );
                enc.copy_buffer_to_buffer(
                    &b.grad,
                    0,
                    &b.readback,
                    0,
                    width as u64 * rows as u64 * 4,
                );
                self.queue.submit([enc.finish()])
            })?;
            let n = width as usize * rows as usize;
            let slice = b.readback.slice(0..n as u64 * 4);
            map_for_reading(&self.device, &self.map_state, &slice, sub)?;
            {
                let view = slice
                    .get_mapped_range()
                    .map_err(|e| Error::Gpu(e.to_string()))?;
                let dst = &mut out[y0 as usize * width as usize..][..n];
                dst.copy_from_slice(bytemuck::cast_slice(&view));
            }
            b.readback.unmap();
            y0 += rows;
        }
        Ok(out)
    }

    /// Gradient + vote over the whole frame; returns the accumulator (`cells` long).
    pub fn vote(
        &mut self,
        gray: &[u8],
        width: u32,
        height: u32,
        params: &HoughParams,
        table: &[[f32; 2]],
        cells: usize,
    ) -> Result<Vec<u32>> {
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
        self.ensure(width, height, cells as u64, table.len() as u64)?;
        let device = self.device.clone();
        let b = self.buffers.as_ref().ok_or_else(unallocated)?;
        {
            if !table.is_empty() {
                self.queue
                    .write_buffer(&b.table, 0, bytemuck::cast_slice(table));
            }
            let mut enc = device.create_command_encoder(&Default::default());
            enc.clear_buffer(&b.acc, 0, Some(acc_bytes.next_multiple_of(4)));
            self.queue.submit([enc.finish()]);
        }
        let band = self.band_rows(width, height);
        let mut y0 = 1;
        while y0 < height - 1 {
            let rows = band.min(height - 1 - y0);
            let mut p = *params;
            p.counts[1] = y0;
            p.counts[2] = rows;
            let sub = checked(&device, "voting", || {
                let mut enc = device.create_command_encoder(&Default::default());
                Self::record_gradient(
                    &self.queue,
                    &self.grad_pipeline,
                    b,
                    &mut self.staging,
                    &mut enc,
                    gray,
                    width,
                    y0,
                    rows,
                );
                self.queue
                    .write_buffer(&b.hough_params, 0, bytemuck::bytes_of(&p));
                {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("hough"),
                        timestamp_writes: None,
                    });
                    pass.set_pipeline(&self.hough_pipeline);
                    pass.set_bind_group(0, &b.hough_bind, &[]);
                    let (gx, gy) = grid(width as u64 * rows as u64);
                    pass.dispatch_workgroups(gx, gy, 1);
                }
                self.queue.submit([enc.finish()])
            })?;
            // Bands share the gray and gradient buffers: wait before the next upload.
            self.device.poll(wgpu::PollType::Wait {
                submission_index: Some(sub.clone()),
                timeout: None,
            })?;
            y0 += rows;
        }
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
