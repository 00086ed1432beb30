//! Vulkan instance, device choice (discrete, then integrated, then CPU), the queue, the memory
//! allocator and the validation layer, whose errors are counted so tests can fail on them.

use anyhow::{anyhow, bail, Context, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use raw_window_handle::{RawDisplayHandle, RawWindowHandle};
use std::ffi::{c_void, CStr};
use std::mem::ManuallyDrop;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Mutex;

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";
const NO_DRIVER: &str = "no Vulkan driver found: install one (on Debian/Ubuntu: apt-get install mesa-vulkan-drivers libvulkan1 for the CPU driver lavapipe), or use --backend cpu";

#[derive(Debug, Clone, Default)]
pub struct GpuOptions {
    /// Device name substring or index (as listed by `tricast devices`); default: the best.
    pub device: Option<String>,
    /// Enable the Khronos validation layer; its errors fail [`GpuContext::check_validation`].
    pub validation: bool,
    /// Device memory (MiB) the bricks may take (the field's, then the translucent labels');
    /// beyond it they are streamed through a pool of this size (`gpu::brick_pool`). Default:
    /// [`DeviceInfo::default_budget`].
    pub gpu_memory_mib: Option<u64>,
    /// Translucent labels will be drawn beside the field: the field's bricks take at most half
    /// the budget ([`DeviceInfo::field_budget`]), so that a field beyond it, pooled, leaves the
    /// labels' bricks the other half.
    pub layers_beside_field: bool,
}

#[derive(Debug, Clone)]
pub struct DeviceInfo {
    pub index: usize,
    pub name: String,
    pub kind: vk::PhysicalDeviceType,
    pub api_version: String,
    pub max_storage_buffer_range: u64,
    /// Bytes of the largest device-local memory heap.
    pub device_heap: u64,
    /// Bytes of device memory the bricks (the field's, then the translucent labels') may take:
    /// [`GpuOptions::gpu_memory_mib`], or [`DeviceInfo::default_budget`] of the heap.
    pub memory_budget: u64,
    /// [`GpuOptions::layers_beside_field`]: the field's bricks take at most half the budget.
    pub layers_beside_field: bool,
}

impl DeviceInfo {
    /// The bricks' budget when none is given: half the largest device-local heap, leaving the
    /// rest to the frame buffers, the translucent labels and the other programs on the device.
    pub fn default_budget(&self) -> u64 {
        self.device_heap / 2
    }

    /// Bytes of the budget the field's bricks may take before they go through a pool: all of
    /// it, or half when translucent labels are drawn beside it (`beside_layers`; a new
    /// renderer takes [`GpuOptions::layers_beside_field`]).
    pub fn field_budget(&self, beside_layers: bool) -> u64 {
        if beside_layers {
            self.memory_budget / 2
        } else {
            self.memory_budget
        }
    }

    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
            vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
            vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
            vk::PhysicalDeviceType::CPU => "CPU",
            _ => "other",
        }
    }
}

struct Validation {
    errors: AtomicU32,
    first: Mutex<Option<String>>,
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    let msg = if data.is_null() || (*data).p_message.is_null() {
        "(no message)".to_string()
    } else {
        CStr::from_ptr((*data).p_message)
            .to_string_lossy()
            .into_owned()
    };
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        let v = &*(user as *const Validation);
        v.errors.fetch_add(1, Ordering::SeqCst);
        if let Ok(mut f) = v.first.lock() {
            f.get_or_insert_with(|| msg.clone());
        }
        eprintln!("vulkan validation error: {msg}");
    } else if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING) {
        eprintln!("vulkan validation warning: {msg}");
    }
    vk::FALSE
}

/// A window surface the device presents to (the viewer's).
pub struct Presentation {
    pub surface_loader: ash::khr::surface::Instance,
    pub surface: vk::SurfaceKHR,
}

/// The native window a context is opened for: its surface is made before the device is chosen,
/// so that the chosen queue can present to it.
#[derive(Clone, Copy)]
pub struct WindowHandles {
    pub display: RawDisplayHandle,
    pub window: RawWindowHandle,
}

/// An open device with one queue (compute; also graphics and present when opened for a window).
pub struct GpuContext {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    validation: Box<Validation>,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    pub queue_family: u32,
    pub allocator: ManuallyDrop<Mutex<Allocator>>,
    pub info: DeviceInfo,
    /// Nanoseconds per timestamp tick, or `None` if the queue has no timestamps.
    pub timestamp_period: Option<f64>,
    /// The window surface, when opened with [`GpuContext::for_window`].
    pub presentation: Option<Presentation>,
}

fn load_entry() -> Result<ash::Entry> {
    // SAFETY: loading the system Vulkan loader library.
    unsafe { ash::Entry::load() }.map_err(|_| anyhow!(NO_DRIVER))
}

fn create_instance(
    entry: &ash::Entry,
    validation: bool,
    extra_extensions: &[*const std::ffi::c_char],
) -> Result<ash::Instance> {
    let app = vk::ApplicationInfo::default()
        .application_name(c"tricast")
        .api_version(vk::API_VERSION_1_1);
    let mut layers = Vec::new();
    let mut exts = extra_extensions.to_vec();
    if validation {
        // SAFETY: plain enumeration.
        let available = unsafe { entry.enumerate_instance_layer_properties() }?;
        let has = available
            .iter()
            .any(|l| l.layer_name_as_c_str().ok() == Some(VALIDATION_LAYER));
        if !has {
            bail!("the Vulkan validation layer was requested but is not installed (on Debian/Ubuntu: apt-get install vulkan-validationlayers)");
        }
        layers.push(VALIDATION_LAYER.as_ptr());
        exts.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    let info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layers)
        .enabled_extension_names(&exts);
    // SAFETY: valid create info; pointers live through the call.
    unsafe { entry.create_instance(&info, None) }.map_err(|e| match e {
        vk::Result::ERROR_INCOMPATIBLE_DRIVER | vk::Result::ERROR_INITIALIZATION_FAILED => {
            anyhow!(NO_DRIVER)
        }
        e => anyhow!("vkCreateInstance failed: {e}"),
    })
}

fn device_infos(instance: &ash::Instance) -> Result<Vec<(vk::PhysicalDevice, DeviceInfo)>> {
    // SAFETY: enumeration on a live instance.
    let devices =
        unsafe { instance.enumerate_physical_devices() }.context("enumerating Vulkan devices")?;
    Ok(devices
        .into_iter()
        .enumerate()
        .map(|(index, pd)| {
            // SAFETY: pd comes from this instance.
            let p = unsafe { instance.get_physical_device_properties(pd) };
            let name = p
                .device_name_as_c_str()
                .map(|c| c.to_string_lossy().into_owned())
                .unwrap_or_default();
            let v = p.api_version;
            // SAFETY: as above.
            let memory = unsafe { instance.get_physical_device_memory_properties(pd) };
            let device_heap = memory
                .memory_heaps_as_slice()
                .iter()
                .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
                .map(|h| h.size)
                .max()
                .unwrap_or(0);
            (
                pd,
                DeviceInfo {
                    index,
                    name,
                    kind: p.device_type,
                    api_version: format!(
                        "{}.{}.{}",
                        vk::api_version_major(v),
                        vk::api_version_minor(v),
                        vk::api_version_patch(v)
                    ),
                    max_storage_buffer_range: p.limits.max_storage_buffer_range as u64,
                    device_heap,
                    memory_budget: device_heap / 2,
                    layers_beside_field: false,
                },
            )
        })
        .collect())
}

/// The Vulkan devices present, in the loader's order.
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let entry = load_entry()?;
    let instance = create_instance(&entry, false, &[])?;
    let infos = device_infos(&instance);
    // SAFETY: nothing else uses the instance.
    unsafe { instance.destroy_instance(None) };
    Ok(infos?.into_iter().map(|(_, i)| i).collect())
}

fn rank(kind: vk::PhysicalDeviceType) -> u32 {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

impl GpuContext {
    /// A compute-only context.
    pub fn new(opts: &GpuOptions) -> Result<GpuContext> {
        Self::open(opts, None)
    }

    /// A context whose queue does compute, graphics and presentation to `window`.
    pub fn for_window(opts: &GpuOptions, window: WindowHandles) -> Result<GpuContext> {
        Self::open(opts, Some(window))
    }

    fn open(opts: &GpuOptions, window: Option<WindowHandles>) -> Result<GpuContext> {
        let entry = load_entry()?;
        let surface_exts = match window {
            Some(w) => ash_window::enumerate_required_extensions(w.display)
                .context("this window system has no Vulkan surface support")?
                .to_vec(),
            None => Vec::new(),
        };
        let instance = create_instance(&entry, opts.validation, &surface_exts)?;
        let presentation = match window {
            Some(w) => {
                // SAFETY: the handles come from a live window that outlives the context (the
                // viewer drops the context first).
                let surface = unsafe {
                    ash_window::create_surface(&entry, &instance, w.display, w.window, None)
                }
                .context("creating the window surface")?;
                Some(Presentation {
                    surface_loader: ash::khr::surface::Instance::new(&entry, &instance),
                    surface,
                })
            }
            None => None,
        };
        let validation = Box::new(Validation {
            errors: AtomicU32::new(0),
            first: Mutex::new(None),
        });
        let debug = if opts.validation {
            let du = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
                        | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(debug_callback))
                .user_data(&*validation as *const Validation as *mut c_void);
            // SAFETY: the callback's user data (a Box) outlives the messenger (destroyed in Drop).
            let m = unsafe { du.create_debug_utils_messenger(&info, None) }?;
            Some((du, m))
        } else {
            None
        };
        let infos = device_infos(&instance)?;
        if infos.is_empty() {
            bail!("{NO_DRIVER}");
        }
        let chosen = match &opts.device {
            Some(sel) => {
                let by_index = sel
                    .parse::<usize>()
                    .ok()
                    .and_then(|i| infos.iter().find(|(_, d)| d.index == i));
                let lower = sel.to_lowercase();
                by_index
                    .or_else(|| {
                        infos
                            .iter()
                            .find(|(_, d)| d.name.to_lowercase().contains(&lower))
                    })
                    .with_context(|| {
                        let names: Vec<String> = infos
                            .iter()
                            .map(|(_, d)| format!("{}: {}", d.index, d.name))
                            .collect();
                        format!(
                            "no Vulkan device matches {sel:?} (devices: {})",
                            names.join(", ")
                        )
                    })?
            }
            None => infos
                .iter()
                .min_by_key(|(_, d)| (rank(d.kind), d.index))
                .context("no device")?,
        };
        let (physical, mut info) = chosen.clone();
        info.memory_budget = match opts.gpu_memory_mib {
            Some(mib) => mib.saturating_mul(1 << 20),
            None => info.default_budget(),
        };
        info.layers_beside_field = opts.layers_beside_field;
        // SAFETY: physical comes from this instance.
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
        let needed = if presentation.is_some() {
            vk::QueueFlags::COMPUTE | vk::QueueFlags::GRAPHICS
        } else {
            vk::QueueFlags::COMPUTE
        };
        let (qf, qprops) = families
            .iter()
            .enumerate()
            .find(|(i, f)| {
                f.queue_flags.contains(needed)
                    && presentation.as_ref().is_none_or(|p| {
                        // SAFETY: valid family index, surface of this instance.
                        unsafe {
                            p.surface_loader
                                .get_physical_device_surface_support(physical, *i as u32, p.surface)
                        }
                        .unwrap_or(false)
                    })
            })
            .with_context(|| {
                if presentation.is_some() {
                    format!(
                        "device {} has no queue that computes, draws and presents to this window",
                        info.name
                    )
                } else {
                    format!("device {} has no compute queue", info.name)
                }
            })?;
        let queue_family = qf as u32;
        // SAFETY: as above.
        let limits = unsafe { instance.get_physical_device_properties(physical) }.limits;
        let timestamp_period =
            (qprops.timestamp_valid_bits > 0).then_some(limits.timestamp_period as f64);
        let prio = [1.0f32];
        let qinfo = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&prio)];
        let device_exts = if presentation.is_some() {
            vec![ash::khr::swapchain::NAME.as_ptr()]
        } else {
            Vec::new()
        };
        let dinfo = vk::DeviceCreateInfo::default()
            .queue_create_infos(&qinfo)
            .enabled_extension_names(&device_exts);
        // SAFETY: valid create info for this physical device.
        let device = unsafe { instance.create_device(physical, &dinfo, None) }
            .context("vkCreateDevice failed")?;
        // SAFETY: family and index 0 exist.
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device: physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        })
        .context("creating the GPU memory allocator")?;
        Ok(GpuContext {
            entry,
            instance,
            debug,
            validation,
            physical,
            device,
            queue,
            queue_family,
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
            info,
            timestamp_period,
            presentation,
        })
    }

    /// A command pool on the queue's family with one primary command buffer that can be reset
    /// and re-recorded (the caller destroys the pool, which frees the buffer).
    pub fn command_buffer(&self) -> Result<(vk::CommandPool, vk::CommandBuffer)> {
        // SAFETY: object creation on a live device with valid create infos.
        unsafe {
            let pool = self.device.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(self.queue_family)
                    .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
                None,
            )?;
            match self.device.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            ) {
                Ok(cbs) => Ok((pool, cbs[0])),
                Err(e) => {
                    self.device.destroy_command_pool(pool, None);
                    Err(e.into())
                }
            }
        }
    }

    /// Number of validation errors reported so far.
    pub fn validation_errors(&self) -> u32 {
        self.validation.errors.load(Ordering::SeqCst)
    }

    /// An error if the validation layer reported any error.
    pub fn check_validation(&self) -> Result<()> {
        let n = self.validation_errors();
        if n > 0 {
            let first = self
                .validation
                .first
                .lock()
                .ok()
                .and_then(|f| f.clone())
                .unwrap_or_default();
            bail!("{n} Vulkan validation error(s); first: {first}");
        }
        Ok(())
    }
}

impl Drop for GpuContext {
    fn drop(&mut self) {
        // SAFETY: all objects created from the device are destroyed by their owners before the
        // context (GpuRenderer holds the context last); the allocator goes before the device.
        unsafe {
            let _ = self.device.device_wait_idle();
            ManuallyDrop::drop(&mut self.allocator);
            self.device.destroy_device(None);
            if let Some(p) = self.presentation.take() {
                p.surface_loader.destroy_surface(p.surface, None);
            }
            if let Some((du, m)) = self.debug.take() {
                du.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}
