//! Which adapter a renderer opens, and how provenance names it.

use serde::{Deserialize, Serialize};

use super::RenderError;

/// What a renderer runs on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct AdapterDescription {
    /// Adapter name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub name: String,
    /// Backend, e.g. `Gl`, `Vulkan`.
    pub backend: String,
    /// Device type, e.g. `Cpu`, `DiscreteGpu`.
    pub device_type: String,
    /// Driver description.
    pub driver: String,
    /// MSAA samples used.
    pub samples: u32,
}

/// The order in which [`super::Renderer::new`] prefers adapters, lowest first: hardware GPUs
/// (discrete, integrated) before virtual and CPU ones, then by backend. Among CPU adapters GL
/// comes first: Mesa's llvmpipe through GL rendered every committed dataset and result file,
/// and lavapipe (the same rasterizer behind Vulkan, which installing ffmpeg pulls in through
/// `mesa-vulkan-drivers`) draws edges differently: 3 % of a 64 px pouring frame's pixels on
/// average, enough to change 3 of 17 re-run closed-loop trials of a TCN. wgpu's own choice
/// takes Vulkan whenever it exists, so the pixels a machine renders would depend on what else
/// is installed on it. For GPUs the native APIs come before GL.
pub fn adapter_rank(device_type: wgpu::DeviceType, backend: wgpu::Backend) -> (u8, u8) {
    use wgpu::{Backend, DeviceType};
    let device = match device_type {
        DeviceType::DiscreteGpu => 0,
        DeviceType::IntegratedGpu => 1,
        DeviceType::Other => 2,
        DeviceType::VirtualGpu => 3,
        DeviceType::Cpu => 4,
    };
    let api = match (device_type, backend) {
        (DeviceType::Cpu, Backend::Gl) => 0,
        (_, Backend::Vulkan | Backend::Metal | Backend::Dx12) => 1,
        (_, Backend::Gl) => 2,
        _ => 3,
    };
    (device, api)
}

/// The adapter of `instance` that [`adapter_rank`] prefers, among those whose name contains
/// `WGPU_ADAPTER_NAME` (case-insensitive) where that is set; ties keep wgpu's order.
pub(super) fn choose_adapter(instance: &wgpu::Instance) -> Result<wgpu::Adapter, RenderError> {
    let wanted = std::env::var("WGPU_ADAPTER_NAME")
        .ok()
        .map(|n| n.to_lowercase());
    let adapters: Vec<(wgpu::AdapterInfo, wgpu::Adapter)> =
        pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
            .into_iter()
            .map(|a| (a.get_info(), a))
            .collect();
    let found: Vec<String> = adapters
        .iter()
        .map(|(i, _)| format!("{} ({:?})", i.name, i.backend))
        .collect();
    adapters
        .into_iter()
        .filter(|(i, _)| {
            wanted
                .as_ref()
                .is_none_or(|n| i.name.to_lowercase().contains(n))
        })
        .min_by_key(|(i, _)| adapter_rank(i.device_type, i.backend))
        .map(|(_, a)| a)
        .ok_or_else(|| {
            RenderError::NoAdapter(match wanted {
                Some(n) => format!(
                    "none named like WGPU_ADAPTER_NAME={n:?} among [{}]",
                    found.join(", ")
                ),
                None => "no adapter on any enabled backend".into(),
            })
        })
}

impl AdapterDescription {
    /// `name via Backend`, as provenance records a renderer: llvmpipe is one name on two
    /// backends that rasterize differently.
    pub fn label(&self) -> String {
        format!("{} via {}", self.name, self.backend)
    }
}

#[cfg(test)]
mod tests {
    use wgpu::{Backend, DeviceType};

    use super::adapter_rank;

    #[test]
    fn gpus_come_first_and_a_cpu_renders_through_gl() {
        let rank = adapter_rank;
        // Both of Mesa's CPU rasterizers installed: GL's, the one the committed data used.
        assert!(rank(DeviceType::Cpu, Backend::Gl) < rank(DeviceType::Cpu, Backend::Vulkan));
        // Any hardware GPU beats a CPU adapter, and takes its native API over GL.
        assert!(rank(DeviceType::IntegratedGpu, Backend::Gl) < rank(DeviceType::Cpu, Backend::Gl));
        assert!(
            rank(DeviceType::DiscreteGpu, Backend::Vulkan)
                < rank(DeviceType::DiscreteGpu, Backend::Gl)
        );
        assert!(
            rank(DeviceType::DiscreteGpu, Backend::Metal)
                < rank(DeviceType::IntegratedGpu, Backend::Vulkan)
        );
    }
}
