//! The one place that knows which Burn backends this binary was built with.
use burn::prelude::Device;

/// Backends a user can ask for with `--device`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceKind {
    /// The CPU (burn-flex).
    Cpu,
    /// An NVIDIA GPU through CUDA (build with `--features cuda`).
    Cuda,
    /// Any GPU through wgpu (build with `--features wgpu`).
    Wgpu,
}

/// The device for `kind`, or an error saying which cargo feature is missing.
pub fn select_device(kind: DeviceKind) -> anyhow::Result<Device> {
    match kind {
        #[cfg(feature = "flex")]
        DeviceKind::Cpu => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        DeviceKind::Cuda => Ok(Device::cuda(0)),
        #[cfg(feature = "wgpu")]
        DeviceKind::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        #[allow(unreachable_patterns)]
        other => anyhow::bail!(
            "this transmatch was built without the {other:?} backend: rebuild with `cargo build --release --features {}`",
            match other {
                DeviceKind::Cpu => "flex",
                DeviceKind::Cuda => "cuda",
                DeviceKind::Wgpu => "wgpu",
            }
        ),
    }
}

/// Name of the backend for reports.
pub fn backend_name(kind: DeviceKind) -> &'static str {
    match kind {
        DeviceKind::Cpu => "flex",
        DeviceKind::Cuda => "cuda",
        DeviceKind::Wgpu => "wgpu",
    }
}

/// The `--device` spelling of a backend.
pub fn backend_label(kind: DeviceKind) -> &'static str {
    match kind {
        DeviceKind::Cpu => "cpu",
        DeviceKind::Cuda => "cuda",
        DeviceKind::Wgpu => "wgpu",
    }
}
