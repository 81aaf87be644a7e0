//! Measures lavapipe's fixed costs: a kernel that only writes N words, and a buffer-to-buffer copy.
use std::time::Instant;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ctx = plumbline::gpu::GpuContext::new_headless()?;
    let (d, q) = (&ctx.device, &ctx.queue);
    let words: u64 = 4090 * 3072 * 3 / 4;
    let mk = |usage| {
        d.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: words * 4,
            usage,
            mapped_at_creation: false,
        })
    };
    let a = mk(wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC);
    let b = mk(wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ);
    for per in [1u32, 3, 12] {
        let src = format!("@group(0) @binding(0) var<storage, read_write> o: array<u32>;
@compute @workgroup_size(64) fn main(@builtin(global_invocation_id) g: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {{
  let i = (g.x + g.y * n.x * 64u) * {per}u;
  for (var k = 0u; k < {per}u; k++) {{ if (i + k < arrayLength(&o)) {{ o[i + k] = i + k; }} }}
}}");
        let m = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: None,
            source: wgpu::ShaderSource::Wgsl(src.into()),
        });
        let p = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: None,
            layout: None,
            module: &m,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        let bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &p.get_bind_group_layout(0),
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: a.as_entire_binding(),
            }],
        });
        let inv = words.div_ceil(per as u64);
        let groups = inv.div_ceil(64);
        let gx = groups.min(65535) as u32;
        let gy = groups.div_ceil(gx as u64) as u32;
        let mut best = f64::MAX;
        for _ in 0..8 {
            let t = Instant::now();
            let mut e = d.create_command_encoder(&Default::default());
            {
                let mut pass = e.begin_compute_pass(&Default::default());
                pass.set_pipeline(&p);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
            }
            q.submit([e.finish()]);
            d.poll(wgpu::PollType::wait_indefinitely())?;
            best = best.min(t.elapsed().as_secs_f64() * 1e3);
        }
        println!("kernel writing {words} words, {per} per invocation: {best:.1} ms");
    }
    let mut best = f64::MAX;
    for _ in 0..8 {
        let t = Instant::now();
        let mut e = d.create_command_encoder(&Default::default());
        e.copy_buffer_to_buffer(&a, 0, &b, 0, words * 4);
        q.submit([e.finish()]);
        d.poll(wgpu::PollType::wait_indefinitely())?;
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    println!("copy of {} MB: {best:.1} ms", words * 4 >> 20);
    Ok(())
}
