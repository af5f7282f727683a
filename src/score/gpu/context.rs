//! Device creation, kept apart from the work: which adapter to take, and a device and
//! queue opened on it with the adapter's own limits. Tests and tools hand in their own.

use crate::{Error, GpuError, Result};

/// Which adapter [`GpuContext::new`] looks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdapterPreference {
    /// Only a hardware adapter (discrete, integrated or virtual GPU); refuse a CPU one.
    HardwareOnly,
    /// The best adapter there is: hardware first, then a CPU adapter such as lavapipe.
    Any,
    /// A CPU adapter (lavapipe) first, then hardware: what tests use.
    Software,
}

/// An adapter's device and queue, with what the engine needs to know about them.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
}

/// A short description of an adapter, such as `llvmpipe (LLVM 15.0.6, 256 bits) (Cpu, vulkan)`.
pub fn adapter_label(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {})", info.name, info.device_type, info.backend)
}

fn type_rank(t: wgpu::DeviceType, prefer: AdapterPreference) -> u32 {
    use wgpu::DeviceType::*;
    let hw = match t {
        DiscreteGpu => 0,
        IntegratedGpu => 1,
        VirtualGpu => 2,
        Other => 3,
        Cpu => 4,
    };
    match (prefer, t) {
        (AdapterPreference::Software, Cpu) => 0,
        (AdapterPreference::Software, _) => 1 + hw,
        _ => hw,
    }
}

fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        wgpu::Backend::Gl => 1,
        _ => 2,
    }
}

/// Every adapter wgpu finds (the environment's `WGPU_BACKEND` applies).
pub fn list_adapters() -> Vec<wgpu::Adapter> {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
}

impl GpuContext {
    /// Picks an adapter by `prefer` and opens a device with the adapter's own limits (so
    /// the largest buffers it allows) and subgroups where offered.
    pub fn new(prefer: AdapterPreference) -> Result<Self> {
        let mut adapters = list_adapters();
        if adapters.is_empty() {
            return Err(Error::Gpu(GpuError::NoAdapter));
        }
        adapters.sort_by_key(|a| {
            let i = a.get_info();
            (type_rank(i.device_type, prefer), backend_rank(i.backend))
        });
        let adapter = adapters.remove(0);
        let info = adapter.get_info();
        if prefer == AdapterPreference::HardwareOnly && info.device_type == wgpu::DeviceType::Cpu {
            return Err(Error::Gpu(GpuError::NoHardwareAdapter {
                found: adapter_label(&info),
            }));
        }
        Self::from_adapter(&adapter)
    }

    /// Opens a device on a given adapter.
    pub fn from_adapter(adapter: &wgpu::Adapter) -> Result<Self> {
        let info = adapter.get_info();
        let features = adapter.features() & wgpu::Features::SUBGROUP;
        let desc = wgpu::DeviceDescriptor {
            label: Some("reefscout"),
            required_features: features,
            required_limits: adapter.limits(),
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| {
            Error::gpu(format!("request a device on {}: {e}", adapter_label(&info)))
        })?;
        Ok(Self {
            device,
            queue,
            info,
        })
    }
}
