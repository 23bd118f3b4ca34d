//! Finding an adapter and opening a device. The solver takes the resulting `GpuContext`, so
//! tests can hand in whichever adapter (lavapipe in CI) they like.

use super::GpuError;
use crate::case::Precision;

/// An open device with what the solver needs to know about it. A clone shares the device and
/// its queue.
#[derive(Clone)]
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// SHADER_F64 is enabled (f64 precision, and the rasteriser's f64 positions).
    pub has_f64: bool,
    /// The adapter's device-local memory, when its backend says (Vulkan: the largest
    /// DEVICE_LOCAL heap); wgpu itself does not report it.
    pub device_local_bytes: Option<u64>,
}

impl GpuContext {
    /// Opens the best adapter: a hardware GPU first; a software one (lavapipe) only when
    /// `allow_software`.
    pub fn new(allow_software: bool, precision: Precision) -> Result<Self, GpuError> {
        let adapter = best_adapter(allow_software).ok_or(GpuError::NoAdapter)?;
        Self::from_adapter(&adapter, precision)
    }

    /// Opens a device on a given adapter with all its limits (so large grids fit) and f64
    /// whenever the adapter has it (required for f64 precision).
    pub fn from_adapter(adapter: &wgpu::Adapter, precision: Precision) -> Result<Self, GpuError> {
        let info = adapter.get_info();
        let mut features = wgpu::Features::empty();
        let has_f64 = adapter.features().contains(wgpu::Features::SHADER_F64);
        if precision == Precision::F64 && !has_f64 {
            return Err(GpuError::NoF64 {
                adapter: describe(&info),
            });
        }
        if has_f64 {
            features |= wgpu::Features::SHADER_F64;
        }
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("rockflow"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| GpuError::Device {
            adapter: describe(&info),
            message: e.to_string(),
        })?;
        Ok(Self {
            device,
            queue,
            info,
            limits,
            has_f64,
            device_local_bytes: device_local_bytes(adapter),
        })
    }

    pub fn describe(&self) -> String {
        describe(&self.info)
    }
    /// Bytes wgpu has allocated on this device (its allocator report; None where the backend
    /// gives none): the `device_memory_bytes` of every GPU backend.
    pub fn allocated_bytes(&self) -> Option<u64> {
        self.device
            .generate_allocator_report()
            .map(|r| r.total_allocated_bytes)
    }
}

/// The largest DEVICE_LOCAL memory heap of a Vulkan adapter (vkGetPhysicalDeviceMemoryProperties
/// through wgpu-hal: wgpu has no portable query); None on other backends. On a software adapter
/// (lavapipe) the heap is host memory, so the host check applies as well.
pub fn device_local_bytes(adapter: &wgpu::Adapter) -> Option<u64> {
    // SAFETY: the hal adapter is only read (its instance and physical device handles), while
    // `adapter` keeps it alive; no Vulkan object is created or destroyed.
    let hal = unsafe { adapter.as_hal::<wgpu::hal::api::Vulkan>() }?;
    let instance = hal.shared_instance().raw_instance();
    // SAFETY: the physical device belongs to this instance.
    let props =
        unsafe { instance.get_physical_device_memory_properties(hal.raw_physical_device()) };
    props
        .memory_heaps_as_slice()
        .iter()
        .filter(|h| h.flags.contains(ash::vk::MemoryHeapFlags::DEVICE_LOCAL))
        .map(|h| h.size)
        .max()
}

/// "name (type, backend, driver)".
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, {} {})",
        info.name, info.device_type, info.backend, info.driver, info.driver_info
    )
}

/// Mesa complains on stderr when XDG_RUNTIME_DIR is unset; give it a private directory.
fn quiet_mesa() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
            let dir = std::env::temp_dir().join(format!("rockflow-xdg-{}", std::process::id()));
            if std::fs::create_dir_all(&dir).is_ok() {
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt;
                    let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
                }
                std::env::set_var("XDG_RUNTIME_DIR", &dir);
            }
        }
    });
}

/// The instance: Vulkan only on Linux (avoids a noisy GL probe) unless WGPU_BACKEND says
/// otherwise.
pub fn instance() -> wgpu::Instance {
    quiet_mesa();
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = if cfg!(target_os = "linux") {
        wgpu::Backends::VULKAN
    } else {
        wgpu::Backends::PRIMARY
    };
    desc.backends = desc.backends.with_env();
    wgpu::Instance::new(desc)
}

/// All adapters wgpu sees.
pub fn adapters() -> Vec<wgpu::Adapter> {
    let inst = instance();
    pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()))
}

fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 4,
        wgpu::DeviceType::IntegratedGpu => 3,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 1,
        wgpu::DeviceType::Other => 0,
    }
}

fn is_hardware(t: wgpu::DeviceType) -> bool {
    rank(t) >= 2
}

/// The preferred adapter (hardware first).
pub fn best_adapter(allow_software: bool) -> Option<wgpu::Adapter> {
    adapters()
        .into_iter()
        .filter(|a| allow_software || is_hardware(a.get_info().device_type))
        .max_by_key(|a| rank(a.get_info().device_type))
}

/// Whether `--backend auto` should take the GPU.
pub fn hardware_gpu_available() -> bool {
    best_adapter(false).is_some()
}
