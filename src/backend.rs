//! The one door to the engines: [`Backend::open`] turns a [`BackendChoice`] into an open GPU context
//! or the CPU twins, and says why `Auto` fell back to the CPU as a value ([`Opened::fallback`]).
//!
//! Detection ([`crate::detect::Detector`]), correction ([`crate::correct::Corrector`]), the warp
//! ([`crate::warp::Warper`]), the experiments and the command-line tool all open their engine here.
//! The library prints nothing; the caller decides whether and how to mention a fallback.

use crate::error::{Error, Result};

/// Which engine runs the kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// The GPU; fail when no adapter can be opened.
    Gpu,
    /// The CPU twins.
    Cpu,
    /// The GPU when a hardware adapter exists, else the CPU (the reason is returned, not
    /// printed). A software adapter (lavapipe: [`wgpu::DeviceType::Cpu`]) is slower than the CPU
    /// twins at every kernel, so `Auto` takes it only where `WGPU_ADAPTER_NAME` names it.
    #[default]
    Auto,
}

impl std::str::FromStr for BackendChoice {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "gpu" => Ok(BackendChoice::Gpu),
            "cpu" => Ok(BackendChoice::Cpu),
            "auto" => Ok(BackendChoice::Auto),
            other => Err(Error::setting(
                "backend",
                format!("backend {other:?} is not one of gpu, cpu, auto"),
            )),
        }
    }
}

/// An open engine: a GPU context, or the CPU twins.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Backend {
    /// The CPU twins of every kernel.
    Cpu,
    /// A GPU device and queue.
    #[cfg(feature = "gpu")]
    Gpu(Box<crate::gpu::GpuContext>),
}

/// What [`Backend::open`] returns: the engine and, when `Auto` settled for the CPU, why.
#[derive(Debug, Clone)]
pub struct Opened {
    /// The engine.
    pub backend: Backend,
    /// Why `Auto` fell back to the CPU (`None` when it got what it asked for).
    pub fallback: Option<String>,
    /// `fallback` names a software adapter `Auto` passed over for the faster CPU twins: a choice
    /// rather than a failure, which the command line leaves unsaid (`plumbline devices` says it).
    pub software_adapter: bool,
}

/// The variable naming the adapter to open (a substring of its name), as wgpu's own tools read it:
/// set, `Auto` opens that adapter even where it renders in software.
pub const ADAPTER_NAME_VARIABLE: &str = "WGPU_ADAPTER_NAME";

/// The reason given when the GPU is asked of a build without the `gpu` feature.
#[cfg(not(feature = "gpu"))]
const NO_GPU_FEATURE: &str =
    "this build of plumbline has no GPU support (the `gpu` feature is off)";

impl Backend {
    /// Opens the chosen engine: `Gpu` fails without an adapter, `Cpu` never touches the GPU, `Auto`
    /// takes the GPU when a hardware adapter opens (a software one only when `WGPU_ADAPTER_NAME`
    /// names it) and otherwise the CPU, with the reason in [`Opened::fallback`].
    pub fn open(choice: BackendChoice) -> Result<Opened> {
        match choice {
            BackendChoice::Cpu => Ok(Opened {
                backend: Backend::Cpu,
                fallback: None,
                software_adapter: false,
            }),
            BackendChoice::Gpu => Ok(Opened {
                backend: Self::open_gpu()?,
                fallback: None,
                software_adapter: false,
            }),
            BackendChoice::Auto => Ok(Self::open_auto()),
        }
    }

    #[cfg(feature = "gpu")]
    fn open_gpu() -> Result<Backend> {
        crate::gpu::GpuContext::new_headless().map(|c| Backend::Gpu(Box::new(c)))
    }

    /// `Auto`: the preferred adapter's device, unless the adapter renders in software and
    /// `WGPU_ADAPTER_NAME` does not name it (decided before a device is made), else the CPU.
    #[cfg(feature = "gpu")]
    fn open_auto() -> Opened {
        let cpu = |reason: String, software_adapter| Opened {
            backend: Backend::Cpu,
            fallback: Some(reason),
            software_adapter,
        };
        let adapter = match crate::gpu::preferred_adapter() {
            Ok(a) => a,
            Err(e) => return cpu(e.to_string(), false),
        };
        let info = adapter.get_info();
        if info.device_type == wgpu::DeviceType::Cpu
            && std::env::var_os(ADAPTER_NAME_VARIABLE).is_none()
        {
            let reason = format!(
                "the only GPU adapter, {}, renders in software and is slower than the CPU backend \
                 (--backend gpu, or {ADAPTER_NAME_VARIABLE} naming it, runs on it)",
                crate::gpu::describe_adapter(&info)
            );
            return cpu(reason, true);
        }
        match crate::gpu::GpuContext::on_adapter(&adapter, true) {
            Ok(c) => Opened {
                backend: Backend::Gpu(Box::new(c)),
                fallback: None,
                software_adapter: false,
            },
            Err(e) => cpu(e.to_string(), false),
        }
    }

    #[cfg(not(feature = "gpu"))]
    fn open_auto() -> Opened {
        Opened {
            backend: Backend::Cpu,
            fallback: Some(Error::NoAdapter(NO_GPU_FEATURE.into()).to_string()),
            software_adapter: false,
        }
    }

    #[cfg(not(feature = "gpu"))]
    fn open_gpu() -> Result<Backend> {
        Err(Error::NoAdapter(NO_GPU_FEATURE.into()))
    }

    /// A one-line description: `cpu`, or `gpu: ` and the adapter.
    pub fn describe(&self) -> String {
        match self {
            Backend::Cpu => "cpu".into(),
            #[cfg(feature = "gpu")]
            Backend::Gpu(ctx) => format!("gpu: {}", ctx.describe()),
        }
    }

    /// Whether this is the CPU twin.
    pub fn is_cpu(&self) -> bool {
        matches!(self, Backend::Cpu)
    }
}

/// Silences Mesa's device-select layer where it would print `error: XDG_RUNTIME_DIR is invalid or
/// not set in the environment.` on stderr (twice an adapter request): sets `NODEVICE_SELECT=1` when
/// `XDG_RUNTIME_DIR` is unset, empty or not a folder, unless the caller set `NODEVICE_SELECT`
/// already. The layer only matters for choosing among several GPUs, which wgpu does itself. It sets
/// an environment variable of the process, so call it at start-up, before other threads run (the
/// binary and the Python module do).
pub fn quiet_device_select() {
    let runtime_ok = std::env::var_os("XDG_RUNTIME_DIR")
        .filter(|d| !d.is_empty())
        .is_some_and(|d| std::path::Path::new(&d).is_dir());
    if !runtime_ok && std::env::var_os("NODEVICE_SELECT").is_none() {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_is_opened_without_a_fallback() {
        let opened = Backend::open(BackendChoice::Cpu).expect("cpu");
        assert!(opened.backend.is_cpu());
        assert!(opened.fallback.is_none());
        assert_eq!(opened.backend.describe(), "cpu");
    }

    #[test]
    fn choices_parse_and_a_bad_one_names_the_value_not_a_flag() {
        assert_eq!(
            "GPU".parse::<BackendChoice>().ok(),
            Some(BackendChoice::Gpu)
        );
        assert_eq!(
            "auto".parse::<BackendChoice>().ok(),
            Some(BackendChoice::Auto)
        );
        let err = "metal".parse::<BackendChoice>().expect_err("refused");
        assert!(
            matches!(
                err,
                Error::Setting {
                    field: "backend",
                    ..
                }
            ),
            "{err:?}"
        );
        let text = err.to_string();
        assert!(text.contains("\"metal\"") && !text.contains("--"), "{text}");
    }

    /// Without the `gpu` feature, `Auto` settles for the CPU and says why; `Gpu` is refused.
    #[cfg(not(feature = "gpu"))]
    #[test]
    fn without_the_gpu_feature_auto_falls_back_and_gpu_is_refused() {
        let opened = Backend::open(BackendChoice::Auto).expect("auto");
        assert!(opened.backend.is_cpu());
        assert!(opened
            .fallback
            .as_deref()
            .is_some_and(|r| r.contains("`gpu` feature")));
        let err = Backend::open(BackendChoice::Gpu).expect_err("no GPU in this build");
        assert!(err.to_string().contains("no GPU support"), "{err}");
    }
}
