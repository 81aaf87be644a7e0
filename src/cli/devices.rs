//! `plumbline devices`: the GPU adapters wgpu can open, with their storage-binding limits.

use std::io::Write;

use anyhow::Result;

/// Runs `devices`.
#[cfg(feature = "gpu")]
pub(crate) fn run(out: &mut dyn Write) -> Result<()> {
    let adapters = plumbline::gpu::list_adapters();
    if adapters.is_empty() {
        writeln!(out, "no GPU adapters (the CPU backend is always available)")?;
    }
    // The variables that choose among adapters, where they would leave `--backend gpu` none.
    if let Ok(v) = std::env::var("WGPU_BACKEND") {
        if !wgpu::Backends::from_comma_list(&v).contains(wgpu::Backends::VULKAN) {
            writeln!(
                out,
                "note: WGPU_BACKEND={v:?} leaves out Vulkan, the one backend this build has \
                 (unset it, or give vulkan)"
            )?;
        }
    }
    if let Ok(want) = std::env::var(plumbline::backend::ADAPTER_NAME_VARIABLE) {
        let w = want.to_lowercase();
        if !adapters.is_empty()
            && !adapters
                .iter()
                .any(|(i, _)| i.name.to_lowercase().contains(&w))
        {
            writeln!(
                out,
                "note: WGPU_ADAPTER_NAME={want:?} names none of these adapters: --backend gpu \
                 will refuse, and auto will use the CPU"
            )?;
        }
    }
    for (i, (info, limits)) in adapters.iter().enumerate() {
        writeln!(
            out,
            "{i}: {}, driver {} {}; max storage binding {} MiB, max buffer {} MiB",
            plumbline::gpu::describe_adapter(info),
            info.driver,
            info.driver_info,
            limits.max_storage_buffer_binding_size >> 20,
            limits.max_buffer_size >> 20
        )?;
    }
    if !adapters.is_empty()
        && adapters
            .iter()
            .all(|(i, _)| i.device_type == wgpu::DeviceType::Cpu)
    {
        writeln!(
            out,
            "note: every adapter renders in software, slower than the CPU backend: auto uses the \
             CPU unless {} names one (--backend gpu runs on it)",
            plumbline::backend::ADAPTER_NAME_VARIABLE
        )?;
    }
    Ok(())
}

/// Runs `devices` in a build without the `gpu` feature.
#[cfg(not(feature = "gpu"))]
pub(crate) fn run(out: &mut dyn Write) -> Result<()> {
    writeln!(
        out,
        "no GPU adapters: this build has no GPU support (the CPU backend is always available)"
    )?;
    Ok(())
}
