//! Instance, device choice, queue, memory allocator and the validation messenger.
//!
//! Headless unless [`ContextDesc::surface_extensions`] asks for a window's surface (the
//! `present` feature). One queue that does graphics and
//! compute is used for everything; every submission waits on a fence (see `command.rs`).

use std::ffi::{c_void, CStr};
use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex};

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};

use crate::error::{GpuError, Result};

/// How to open a device.
#[derive(Clone, Debug, Default)]
pub struct ContextDesc {
    /// Pick the first device whose name contains this (case-insensitive), instead of the
    /// discrete-first order.
    pub device_name: Option<String>,
    /// Enable the Khronos validation layer and collect its warnings and errors. `None` reads the
    /// environment variable `FIBLET_VALIDATION` (`1` turns it on).
    pub validation: Option<bool>,
    /// Instance extensions a window surface needs (`present::surface_extensions`); when set,
    /// the device also gets `VK_KHR_swapchain`. Empty: headless.
    pub surface_extensions: &'static [*const std::ffi::c_char],
}

/// What the chosen device is and can do, read once at start.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    pub name: String,
    pub device_type: vk::PhysicalDeviceType,
    /// Subgroup width of compute-like stages (8 on lavapipe, 32 on NVIDIA).
    pub subgroup_size: u32,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f64,
    /// Bits of the timestamp counter that are valid on our queue.
    pub timestamp_valid_bits: u32,
    /// VK_EXT_mesh_shader with task shaders was found and enabled.
    pub mesh_shader: bool,
    /// Bresenham lines (VK_EXT_line_rasterization) were found and enabled.
    pub bresenham_lines: bool,
    /// 64-bit integer atomics on storage buffers were found and enabled.
    pub buffer_int64_atomics: bool,
    /// 64-bit floats in shaders (the GPU encoder's code choice) were found and enabled.
    pub shader_float64: bool,
    /// Size of the largest device-local heap, in bytes.
    pub device_local_bytes: u64,
    pub max_mesh_output_vertices: u32,
    pub max_mesh_output_primitives: u32,
    pub max_compute_workgroup_invocations: u32,
    /// Largest width or height of a 2-D image (render targets).
    pub max_image_dimension_2d: u32,
}

/// Validation messages gathered by the debug messenger callback.
type Messages = Mutex<Vec<String>>;

struct Debug {
    loader: ash::ext::debug_utils::Instance,
    messenger: vk::DebugUtilsMessengerEXT,
    /// Boxed so that the pointer handed to the layer stays put.
    messages: Box<Messages>,
}

/// An open Vulkan device with its queue and allocator. Shared by every resource through `Arc`.
pub struct Context {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    pub queue_family: u32,
    pub info: DeviceInfo,
    /// Present when `info.mesh_shader`.
    pub mesh: Option<ash::ext::mesh_shader::Device>,
    pub push_descriptor: ash::khr::push_descriptor::Device,
    pub(crate) allocator: ManuallyDrop<Mutex<Allocator>>,
    pub(crate) command_pool: Mutex<vk::CommandPool>,
    debug: Option<Debug>,
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes a valid callback-data pointer for the duration of the call, and
    // `user` is the `Box<Messages>` pointer we registered, which outlives the messenger.
    unsafe {
        if data.is_null() || user.is_null() {
            return vk::FALSE;
        }
        let text = if (*data).p_message.is_null() {
            String::from("(no message)")
        } else {
            CStr::from_ptr((*data).p_message)
                .to_string_lossy()
                .into_owned()
        };
        let messages = &*(user as *const Messages);
        if let Ok(mut list) = messages.lock() {
            list.push(format!("{severity:?}: {text}"));
        }
    }
    vk::FALSE
}

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

impl Context {
    /// Opens the best device (discrete, integrated, virtual, then CPU), or the one named.
    pub fn new(desc: &ContextDesc) -> Result<Arc<Context>> {
        let validation = desc
            .validation
            .unwrap_or_else(|| std::env::var("FIBLET_VALIDATION").is_ok_and(|v| v == "1"));
        // SAFETY: loading the system Vulkan loader runs its initialisation code; we trust the
        // installed libvulkan as every Vulkan program must.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::NoLoader(e.to_string()))?;

        // SAFETY: all create-info structs below live until the calls that read them return; the
        // instance and device are destroyed in `Drop` after every child object.
        unsafe {
            let app = vk::ApplicationInfo::default()
                .application_name(c"fiblet")
                .api_version(vk::API_VERSION_1_3);
            let mut layers = Vec::new();
            let mut extensions = desc.surface_extensions.to_vec();
            if validation {
                let available = entry
                    .enumerate_instance_layer_properties()
                    .map_err(GpuError::vk("vkEnumerateInstanceLayerProperties"))?;
                let found = available
                    .iter()
                    .any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER));
                if !found {
                    return Err(GpuError::MissingFeature {
                        device: "instance".into(),
                        feature: "VK_LAYER_KHRONOS_validation (install `vulkan-validationlayers`)"
                            .into(),
                    });
                }
                layers.push(VALIDATION_LAYER.as_ptr());
                extensions.push(ash::ext::debug_utils::NAME.as_ptr());
            }
            let instance_info = vk::InstanceCreateInfo::default()
                .application_info(&app)
                .enabled_layer_names(&layers)
                .enabled_extension_names(&extensions);
            let instance = match entry.create_instance(&instance_info, None) {
                Ok(i) => i,
                Err(vk::Result::ERROR_INCOMPATIBLE_DRIVER) => return Err(GpuError::NoDevice),
                Err(e) => return Err(GpuError::vk("vkCreateInstance")(e)),
            };

            let debug = if validation {
                let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
                let messages: Box<Messages> = Box::default();
                let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                    .message_severity(
                        vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                            | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                    )
                    .message_type(
                        vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                            | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                            | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                    )
                    .pfn_user_callback(Some(debug_callback))
                    .user_data(&*messages as *const Messages as *mut c_void);
                let messenger = loader
                    .create_debug_utils_messenger(&info, None)
                    .map_err(GpuError::vk("vkCreateDebugUtilsMessengerEXT"))?;
                Some(Debug {
                    loader,
                    messenger,
                    messages,
                })
            } else {
                None
            };

            let result = Self::open_device(entry.clone(), instance.clone(), desc);
            match result {
                Ok(mut ctx) => {
                    ctx.debug = debug;
                    Ok(Arc::new(ctx))
                }
                Err(e) => {
                    if let Some(d) = debug {
                        d.loader.destroy_debug_utils_messenger(d.messenger, None);
                    }
                    instance.destroy_instance(None);
                    Err(e)
                }
            }
        }
    }

    /// Names of every device the loader reports, in the order `new` would try them.
    pub fn device_names(&self) -> Vec<String> {
        // SAFETY: the instance is alive for `self`'s lifetime.
        let devices = unsafe { self.instance.enumerate_physical_devices() }.unwrap_or_default();
        devices
            .iter()
            // SAFETY: each handle came from this instance.
            .map(|&p| unsafe { device_name(&self.instance, p) })
            .collect()
    }

    /// # Safety
    /// `instance` must be a live instance created from `entry`.
    unsafe fn open_device(
        entry: ash::Entry,
        instance: ash::Instance,
        desc: &ContextDesc,
    ) -> Result<Context> {
        // SAFETY: caller guarantees `instance` is live; structs outlive the calls.
        unsafe {
            let mut devices = match instance.enumerate_physical_devices() {
                Ok(d) => d,
                Err(vk::Result::ERROR_INITIALIZATION_FAILED) => return Err(GpuError::NoDevice),
                Err(e) => return Err(GpuError::vk("vkEnumeratePhysicalDevices")(e)),
            };
            if devices.is_empty() {
                return Err(GpuError::NoDevice);
            }
            devices.sort_by_key(|&p| {
                crate::map::device_type_rank(instance.get_physical_device_properties(p).device_type)
            });
            let physical = match &desc.device_name {
                Some(wanted) => {
                    let lower = wanted.to_lowercase();
                    let found = devices
                        .iter()
                        .copied()
                        .find(|&p| device_name(&instance, p).to_lowercase().contains(&lower));
                    match found {
                        Some(p) => p,
                        None => {
                            return Err(GpuError::DeviceNotFound {
                                wanted: wanted.clone(),
                                available: devices
                                    .iter()
                                    .map(|&p| device_name(&instance, p))
                                    .collect(),
                            })
                        }
                    }
                }
                None => devices[0],
            };
            let name = device_name(&instance, physical);
            let props = instance.get_physical_device_properties(physical);
            if props.api_version < vk::API_VERSION_1_3 {
                return Err(GpuError::MissingFeature {
                    device: name,
                    feature: "Vulkan 1.3".into(),
                });
            }

            let families = instance.get_physical_device_queue_family_properties(physical);
            let queue_family = families
                .iter()
                .position(|f| {
                    f.queue_flags
                        .contains(vk::QueueFlags::GRAPHICS | vk::QueueFlags::COMPUTE)
                })
                .ok_or_else(|| GpuError::MissingFeature {
                    device: name.clone(),
                    feature: "a graphics+compute queue".into(),
                })? as u32;
            let timestamp_valid_bits = families[queue_family as usize].timestamp_valid_bits;

            let ext_props = instance
                .enumerate_device_extension_properties(physical)
                .map_err(GpuError::vk("vkEnumerateDeviceExtensionProperties"))?;
            let has_ext = |n: &CStr| {
                ext_props
                    .iter()
                    .any(|e| e.extension_name_as_c_str().is_ok_and(|x| x == n))
            };
            if !has_ext(ash::khr::push_descriptor::NAME) {
                return Err(GpuError::MissingFeature {
                    device: name,
                    feature: "VK_KHR_push_descriptor".into(),
                });
            }

            // Query what is supported, then enable exactly that subset of what we use.
            let mut mesh_f = vk::PhysicalDeviceMeshShaderFeaturesEXT::default();
            let mut line_f = vk::PhysicalDeviceLineRasterizationFeaturesEXT::default();
            let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
            let mut f13 = vk::PhysicalDeviceVulkan13Features::default();
            let mut f11 = vk::PhysicalDeviceVulkan11Features::default();
            let has_mesh_ext = has_ext(ash::ext::mesh_shader::NAME);
            let has_line_ext = has_ext(ash::ext::line_rasterization::NAME);
            {
                let mut q = vk::PhysicalDeviceFeatures2::default()
                    .push_next(&mut f11)
                    .push_next(&mut f12)
                    .push_next(&mut f13);
                if has_mesh_ext {
                    q = q.push_next(&mut mesh_f);
                }
                if has_line_ext {
                    q = q.push_next(&mut line_f);
                }
                instance.get_physical_device_features2(physical, &mut q);
                let base = q.features;
                if base.multi_draw_indirect == 0 || f13.dynamic_rendering == 0 {
                    return Err(GpuError::MissingFeature {
                        device: name,
                        feature: "multiDrawIndirect and dynamicRendering".into(),
                    });
                }
            }
            let base_supported = instance.get_physical_device_features(physical);
            let mesh_shader = has_mesh_ext && mesh_f.mesh_shader != 0 && mesh_f.task_shader != 0;
            let bresenham_lines = has_line_ext && line_f.bresenham_lines != 0;
            let buffer_int64_atomics = f12.shader_buffer_int64_atomics != 0;

            let base = vk::PhysicalDeviceFeatures::default()
                .multi_draw_indirect(true)
                .draw_indirect_first_instance(base_supported.draw_indirect_first_instance != 0)
                .shader_int64(base_supported.shader_int64 != 0)
                .shader_float64(base_supported.shader_float64 != 0)
                .fragment_stores_and_atomics(base_supported.fragment_stores_and_atomics != 0)
                .vertex_pipeline_stores_and_atomics(
                    base_supported.vertex_pipeline_stores_and_atomics != 0,
                )
                .pipeline_statistics_query(base_supported.pipeline_statistics_query != 0);
            let mut en11 = vk::PhysicalDeviceVulkan11Features::default()
                .shader_draw_parameters(f11.shader_draw_parameters != 0);
            let mut en12 = vk::PhysicalDeviceVulkan12Features::default()
                .shader_buffer_int64_atomics(buffer_int64_atomics)
                .shader_shared_int64_atomics(f12.shader_shared_int64_atomics != 0)
                .host_query_reset(f12.host_query_reset != 0)
                .scalar_block_layout(f12.scalar_block_layout != 0)
                .storage_buffer8_bit_access(f12.storage_buffer8_bit_access != 0)
                // required by Vulkan 1.3; scenes are addressed through it
                .buffer_device_address(true);
            let mut en13 = vk::PhysicalDeviceVulkan13Features::default()
                .dynamic_rendering(true)
                .synchronization2(f13.synchronization2 != 0)
                .maintenance4(f13.maintenance4 != 0)
                .subgroup_size_control(f13.subgroup_size_control != 0);
            let mut en_mesh = vk::PhysicalDeviceMeshShaderFeaturesEXT::default()
                .mesh_shader(true)
                .task_shader(true);
            let mut en_line =
                vk::PhysicalDeviceLineRasterizationFeaturesEXT::default().bresenham_lines(true);

            let mut dev_exts = vec![ash::khr::push_descriptor::NAME.as_ptr()];
            if !desc.surface_extensions.is_empty() {
                if !has_ext(ash::khr::swapchain::NAME) {
                    return Err(GpuError::MissingFeature {
                        device: name,
                        feature: "VK_KHR_swapchain (presenting to a window)".into(),
                    });
                }
                dev_exts.push(ash::khr::swapchain::NAME.as_ptr());
            }
            if mesh_shader {
                dev_exts.push(ash::ext::mesh_shader::NAME.as_ptr());
            }
            if bresenham_lines {
                dev_exts.push(ash::ext::line_rasterization::NAME.as_ptr());
            }
            let priorities = [1.0f32];
            let queue_info = [vk::DeviceQueueCreateInfo::default()
                .queue_family_index(queue_family)
                .queue_priorities(&priorities)];
            let mut device_info = vk::DeviceCreateInfo::default()
                .queue_create_infos(&queue_info)
                .enabled_extension_names(&dev_exts)
                .enabled_features(&base)
                .push_next(&mut en11)
                .push_next(&mut en12)
                .push_next(&mut en13);
            if mesh_shader {
                device_info = device_info.push_next(&mut en_mesh);
            }
            if bresenham_lines {
                device_info = device_info.push_next(&mut en_line);
            }
            let device = instance
                .create_device(physical, &device_info, None)
                .map_err(GpuError::vk("vkCreateDevice"))?;
            let queue = device.get_device_queue(queue_family, 0);

            let mut sub = vk::PhysicalDeviceSubgroupProperties::default();
            let mut mesh_p = vk::PhysicalDeviceMeshShaderPropertiesEXT::default();
            let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut sub);
            if mesh_shader {
                p2 = p2.push_next(&mut mesh_p);
            }
            instance.get_physical_device_properties2(physical, &mut p2);
            let mem = instance.get_physical_device_memory_properties(physical);
            let device_local_bytes = mem.memory_heaps[..mem.memory_heap_count as usize]
                .iter()
                .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
                .map(|h| h.size)
                .max()
                .unwrap_or(0);
            let info = DeviceInfo {
                name,
                device_type: props.device_type,
                subgroup_size: sub.subgroup_size,
                timestamp_period_ns: f64::from(props.limits.timestamp_period),
                timestamp_valid_bits,
                mesh_shader,
                bresenham_lines,
                shader_float64: base_supported.shader_float64 != 0,
                buffer_int64_atomics,
                device_local_bytes,
                max_mesh_output_vertices: mesh_p.max_mesh_output_vertices,
                max_mesh_output_primitives: mesh_p.max_mesh_output_primitives,
                max_compute_workgroup_invocations: props.limits.max_compute_work_group_invocations,
                max_image_dimension_2d: props.limits.max_image_dimension2_d,
            };

            let allocator = Allocator::new(&AllocatorCreateDesc {
                instance: instance.clone(),
                device: device.clone(),
                physical_device: physical,
                debug_settings: Default::default(),
                buffer_device_address: true,
                allocation_sizes: Default::default(),
            });
            let allocator = match allocator {
                Ok(a) => a,
                Err(source) => {
                    device.destroy_device(None);
                    return Err(GpuError::Alloc {
                        what: "the allocator".into(),
                        source,
                    });
                }
            };
            let pool_info = vk::CommandPoolCreateInfo::default()
                .queue_family_index(queue_family)
                .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
            let command_pool = device
                .create_command_pool(&pool_info, None)
                .map_err(GpuError::vk("vkCreateCommandPool"))?;
            let mesh = mesh_shader.then(|| ash::ext::mesh_shader::Device::new(&instance, &device));
            let push_descriptor = ash::khr::push_descriptor::Device::new(&instance, &device);
            Ok(Context {
                entry,
                instance,
                physical,
                device,
                queue,
                queue_family,
                info,
                mesh,
                push_descriptor,
                allocator: ManuallyDrop::new(Mutex::new(allocator)),
                command_pool: Mutex::new(command_pool),
                debug: None,
            })
        }
    }

    /// Takes the validation messages gathered so far (empty without validation).
    pub fn take_validation_messages(&self) -> Vec<String> {
        match &self.debug {
            Some(d) => d
                .messages
                .lock()
                .map(|mut m| std::mem::take(&mut *m))
                .unwrap_or_default(),
            None => Vec::new(),
        }
    }

    /// Fails with every validation message gathered so far; a test calls it at its end.
    pub fn check_validation(&self) -> Result<()> {
        let messages = self.take_validation_messages();
        if messages.is_empty() {
            Ok(())
        } else {
            Err(GpuError::Validation(messages))
        }
    }

    /// Whether the validation layer is on.
    pub fn validation_enabled(&self) -> bool {
        self.debug.is_some()
    }

    /// Blocks until the device is idle.
    pub fn wait_idle(&self) -> Result<()> {
        // SAFETY: the device is alive; no other thread submits while we wait (queue access is
        // serialised by the command pool lock in `command.rs`).
        unsafe { self.device.device_wait_idle() }.map_err(GpuError::vk("vkDeviceWaitIdle"))
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        // SAFETY: every resource holds an `Arc<Context>`, so none is alive now; waiting for idle
        // makes sure no command still uses the pool or the memory we free.
        unsafe {
            let _ = self.device.device_wait_idle();
            if let Ok(pool) = self.command_pool.lock() {
                self.device.destroy_command_pool(*pool, None);
            }
            ManuallyDrop::drop(&mut self.allocator);
            self.device.destroy_device(None);
            if let Some(d) = self.debug.take() {
                d.loader.destroy_debug_utils_messenger(d.messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// # Safety
/// `physical` must belong to `instance`.
unsafe fn device_name(instance: &ash::Instance, physical: vk::PhysicalDevice) -> String {
    // SAFETY: caller guarantees the handle belongs to the live instance.
    let props = unsafe { instance.get_physical_device_properties(physical) };
    props
        .device_name_as_c_str()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}
