//! The headless GPU context: adapter choice, device creation, error capture.
//!
//! The library never requires this module's context: every GPU type borrows a caller's
//! `wgpu::Device` / `wgpu::Queue`. [`GpuContext::new_headless`] is what [`crate::backend::Backend::open`]
//! opens for `Gpu` and `Auto`. It
//! honours the usual wgpu variables: `WGPU_BACKEND` (default: Vulkan, the only backend compiled in),
//! `WGPU_ADAPTER_NAME` (substring of the adapter name) and `WGPU_POWER_PREF`.

use std::sync::Arc;

use crate::error::{Error, Result};

/// An open device and queue, with what the adapter told us.
#[derive(Debug, Clone)]
pub struct GpuContext {
    /// The device (cheap to clone; shared with the caller's pipeline if they gave it).
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Adapter name, backend, driver.
    pub info: wgpu::AdapterInfo,
    /// The device's limits.
    pub limits: wgpu::Limits,
}

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN.with_env();
    wgpu::Instance::new(desc)
}

/// Every adapter wgpu can see, with its limits.
pub fn list_adapters() -> Vec<(wgpu::AdapterInfo, wgpu::Limits)> {
    let inst = instance();
    pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()))
        .into_iter()
        .map(|a| (a.get_info(), a.limits()))
        .collect()
}

impl GpuContext {
    /// Opens a headless device on the preferred adapter.
    pub fn new_headless() -> Result<Self> {
        Self::open(true)
    }

    /// Opens a headless device on [`preferred_adapter`]; `direct_mapping` lets shared-memory
    /// adapters map storage buffers (saving the staging copies); `false` forces the staged path
    /// discrete GPUs use.
    pub fn open(direct_mapping: bool) -> Result<Self> {
        Self::on_adapter(&preferred_adapter()?, direct_mapping)
    }

    /// Opens a headless device on `adapter`, `direct_mapping` as for [`GpuContext::open`].
    pub fn on_adapter(adapter: &wgpu::Adapter, direct_mapping: bool) -> Result<Self> {
        let info = adapter.get_info();
        // Ask for everything the adapter offers: large frames want the largest storage bindings.
        let limits = adapter.limits();
        // On adapters that share host memory (lavapipe, integrated GPUs) storage buffers may be mapped
        // directly, which saves a staging copy each way; on discrete GPUs they must stay in VRAM.
        let shared_memory = matches!(
            info.device_type,
            wgpu::DeviceType::Cpu | wgpu::DeviceType::IntegratedGpu
        );
        let features = if shared_memory && direct_mapping {
            adapter.features() & wgpu::Features::MAPPABLE_PRIMARY_BUFFERS
        } else {
            wgpu::Features::empty()
        };
        let (device, queue) =
            pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
                label: Some("plumbline"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            }))?;
        // wgpu's default handler panics on an uncaptured error. Every operation of this crate runs
        // inside error scopes (`checked`) and reports its own errors, so nothing is lost here.
        device.on_uncaptured_error(Arc::new(|_e: wgpu::Error| {}));
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
        })
    }

    /// A one-line description: name, backend, type ([`describe_adapter`]).
    pub fn describe(&self) -> String {
        describe_adapter(&self.info)
    }
}

/// The adapter [`GpuContext::open`] takes: the one whose name contains `WGPU_ADAPTER_NAME` where
/// that is set, else wgpu's choice (`WGPU_POWER_PREF`, high performance by default).
pub fn preferred_adapter() -> Result<wgpu::Adapter> {
    let inst = instance();
    match std::env::var(crate::backend::ADAPTER_NAME_VARIABLE) {
        Ok(want) => {
            let want = want.to_lowercase();
            pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()))
                .into_iter()
                .find(|a| a.get_info().name.to_lowercase().contains(&want))
                .ok_or_else(|| {
                    Error::NoAdapter(format!(
                        "no adapter name contains WGPU_ADAPTER_NAME={want:?}"
                    ))
                })
        }
        Err(_) => {
            pollster::block_on(
                inst.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::from_env()
                        .unwrap_or(wgpu::PowerPreference::HighPerformance),
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                }),
            )
            .map_err(|e| Error::NoAdapter(e.to_string()))
        }
    }
}

/// An adapter in one line: name, backend, type.
pub fn describe_adapter(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

/// Runs `f` inside validation and out-of-memory error scopes; a captured error becomes [`Error::Gpu`].
pub fn checked<T>(device: &wgpu::Device, what: &str, f: impl FnOnce() -> T) -> Result<T> {
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let out = f();
    let v = pollster::block_on(validation.pop());
    let o = pollster::block_on(oom.pop());
    match v.or(o) {
        Some(e) => Err(Error::Gpu(format!("{what}: {e}"))),
        None => Ok(out),
    }
}

pub mod layout;
