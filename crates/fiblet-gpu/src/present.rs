//! Presenting frames to a window (feature `present`): surface, swapchain, frames in flight,
//! resize, minimise and device loss, from raw window handles (no windowing crate here).
//!
//! Open the device with [`surface_extensions`] of the window's display in
//! [`ContextDesc::surface_extensions`](crate::ContextDesc), make a [`Presenter`] for the window,
//! then for each frame call [`Presenter::present`] with two recorders: the first gets the
//! swapchain image in `TRANSFER_DST_OPTIMAL` layout (copy or blit the picture into it, as
//! [`blit_to`] does), the second records inside dynamic rendering on that image (an overlay
//! such as [`crate::overlay::Overlay`]). Nothing is drawn while the window has no area.
//!
//! Frames in flight: each of [`FRAMES_IN_FLIGHT`] slots has its command buffer, fence and
//! acquire semaphore; a slot's fence is waited on before its command buffer is recorded again.
//! Resources a caller reuses across frames (a G-buffer, the shading images) are therefore safe
//! to rewrite only after [`Presenter::wait_previous`].

use std::sync::Arc;

use ash::vk;
use raw_window_handle::{HasDisplayHandle, HasWindowHandle, RawDisplayHandle};

use crate::command;
use crate::context::Context;
use crate::error::{GpuError, Result};

/// Command buffers the presenter cycles through.
pub const FRAMES_IN_FLIGHT: usize = 2;

/// The instance extensions a surface on `display` needs (for `ContextDesc::surface_extensions`).
pub fn surface_extensions(display: RawDisplayHandle) -> Result<&'static [*const std::ffi::c_char]> {
    ash_window::enumerate_required_extensions(display).map_err(GpuError::vk(
        "vkEnumerateInstanceExtensionProperties (surface)",
    ))
}

/// A window the presenter can draw to; it is kept alive as long as the surface.
pub trait Window: HasWindowHandle + HasDisplayHandle + Send + Sync {}
impl<T: HasWindowHandle + HasDisplayHandle + Send + Sync> Window for T {}

/// The swapchain image a frame draws into.
#[derive(Clone, Copy, Debug)]
pub struct Target {
    pub image: vk::Image,
    pub view: vk::ImageView,
    pub format: vk::Format,
    pub extent: vk::Extent2D,
}

/// What [`Presenter::present`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Presented {
    /// The frame is on its way to the screen.
    Shown,
    /// Nothing drawn: the window has no area (minimised) or the swapchain was out of date and
    /// has been rebuilt; draw again.
    Skipped,
}

struct Slot {
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    acquired: vk::Semaphore,
}

struct Chain {
    swapchain: vk::SwapchainKHR,
    images: Vec<vk::Image>,
    views: Vec<vk::ImageView>,
    /// One per image: signalled when the image's commands finish, waited on by the present.
    rendered: Vec<vk::Semaphore>,
    extent: vk::Extent2D,
}

/// A window's surface and swapchain on the context's queue.
pub struct Presenter {
    ctx: Arc<Context>,
    /// Held so that the window outlives the surface made from its handles.
    _window: Arc<dyn Window>,
    surface_fn: ash::khr::surface::Instance,
    swapchain_fn: ash::khr::swapchain::Device,
    surface: vk::SurfaceKHR,
    format: vk::SurfaceFormatKHR,
    chain: Option<Chain>,
    pool: vk::CommandPool,
    slots: Vec<Slot>,
    next: usize,
    stale: bool,
    /// Last slot submitted, whose fence [`Self::wait_previous`] waits on.
    last: Option<usize>,
}

impl Presenter {
    /// A surface for `window` on `ctx` (opened with the window display's
    /// [`surface_extensions`]) and a swapchain of `width` × `height` pixels.
    pub fn new(
        ctx: &Arc<Context>,
        window: Arc<dyn Window>,
        width: u32,
        height: u32,
    ) -> Result<Presenter> {
        let display = window
            .display_handle()
            .map_err(|e| GpuError::Parameter(format!("window display handle: {e}")))?
            .as_raw();
        let handle = window
            .window_handle()
            .map_err(|e| GpuError::Parameter(format!("window handle: {e}")))?
            .as_raw();
        // SAFETY: the handles come from a live window that `_window` keeps alive until the
        // surface is destroyed in `Drop`; the instance was created with the extensions of
        // `surface_extensions` (else the call fails with a Vulkan error, not UB, since ash
        // loads the entry point and the loader checks it).
        let surface =
            unsafe { ash_window::create_surface(&ctx.entry, &ctx.instance, display, handle, None) }
                .map_err(GpuError::vk("vkCreate*SurfaceKHR"))?;
        let surface_fn = ash::khr::surface::Instance::new(&ctx.entry, &ctx.instance);
        let swapchain_fn = ash::khr::swapchain::Device::new(&ctx.instance, &ctx.device);
        let mut made = Presenter {
            ctx: ctx.clone(),
            _window: window,
            surface_fn,
            swapchain_fn,
            surface,
            format: vk::SurfaceFormatKHR::default(),
            chain: None,
            pool: vk::CommandPool::null(),
            slots: Vec::new(),
            next: 0,
            stale: false,
            last: None,
        };
        made.init(width, height)?;
        Ok(made)
    }

    fn init(&mut self, width: u32, height: u32) -> Result<()> {
        let ctx = &self.ctx;
        // SAFETY: the surface and physical device are alive; the create infos outlive the calls.
        unsafe {
            let supported = self
                .surface_fn
                .get_physical_device_surface_support(ctx.physical, ctx.queue_family, self.surface)
                .map_err(GpuError::vk("vkGetPhysicalDeviceSurfaceSupportKHR"))?;
            if !supported {
                return Err(GpuError::MissingFeature {
                    device: ctx.info.name.clone(),
                    feature: "presentation to this window from its graphics queue".into(),
                });
            }
            let formats = self
                .surface_fn
                .get_physical_device_surface_formats(ctx.physical, self.surface)
                .map_err(GpuError::vk("vkGetPhysicalDeviceSurfaceFormatsKHR"))?;
            // The shaded picture is display-encoded RGBA8: an UNORM swapchain shows it as is.
            let wanted = [vk::Format::B8G8R8A8_UNORM, vk::Format::R8G8B8A8_UNORM];
            self.format = formats
                .iter()
                .copied()
                .find(|f| wanted.contains(&f.format))
                .or_else(|| formats.first().copied())
                .ok_or_else(|| GpuError::MissingFeature {
                    device: ctx.info.name.clone(),
                    feature: "a surface format".into(),
                })?;
            self.pool = ctx
                .device
                .create_command_pool(
                    &vk::CommandPoolCreateInfo::default()
                        .queue_family_index(ctx.queue_family)
                        .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
                    None,
                )
                .map_err(GpuError::vk("vkCreateCommandPool"))?;
            let cmds = ctx
                .device
                .allocate_command_buffers(
                    &vk::CommandBufferAllocateInfo::default()
                        .command_pool(self.pool)
                        .level(vk::CommandBufferLevel::PRIMARY)
                        .command_buffer_count(FRAMES_IN_FLIGHT as u32),
                )
                .map_err(GpuError::vk("vkAllocateCommandBuffers"))?;
            for cmd in cmds {
                let fence = ctx
                    .device
                    .create_fence(
                        &vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED),
                        None,
                    )
                    .map_err(GpuError::vk("vkCreateFence"))?;
                let acquired = ctx
                    .device
                    .create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
                    .map_err(GpuError::vk("vkCreateSemaphore"))?;
                self.slots.push(Slot {
                    cmd,
                    fence,
                    acquired,
                });
            }
        }
        self.rebuild(width, height)
    }

    /// The swapchain images' format (for an overlay's pipeline).
    pub fn format(&self) -> vk::Format {
        self.format.format
    }

    /// The swapchain's size (0 × 0 before the first frame with an area).
    pub fn extent(&self) -> vk::Extent2D {
        self.chain.as_ref().map(|c| c.extent).unwrap_or_default()
    }

    /// The window was resized: the next frame rebuilds the swapchain.
    pub fn resized(&mut self) {
        self.stale = true;
    }

    fn rebuild(&mut self, width: u32, height: u32) -> Result<()> {
        let ctx = self.ctx.clone();
        ctx.wait_idle()?;
        // SAFETY: the device is idle, so no old swapchain image, view or semaphore is in use;
        // the old swapchain is handed to the new one and then destroyed.
        unsafe {
            let caps = self
                .surface_fn
                .get_physical_device_surface_capabilities(ctx.physical, self.surface)
                .map_err(GpuError::vk("vkGetPhysicalDeviceSurfaceCapabilitiesKHR"))?;
            let extent = if caps.current_extent.width != u32::MAX {
                caps.current_extent
            } else {
                vk::Extent2D {
                    width: width.clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                    height: height
                        .clamp(caps.min_image_extent.height, caps.max_image_extent.height),
                }
            };
            let old = self.chain.take();
            if extent.width == 0 || extent.height == 0 {
                if let Some(old) = old {
                    self.destroy_chain(old);
                }
                self.stale = true;
                return Ok(());
            }
            let mut count = caps.min_image_count + 1;
            if caps.max_image_count > 0 {
                count = count.min(caps.max_image_count);
            }
            let info = vk::SwapchainCreateInfoKHR::default()
                .surface(self.surface)
                .min_image_count(count)
                .image_format(self.format.format)
                .image_color_space(self.format.color_space)
                .image_extent(extent)
                .image_array_layers(1)
                .image_usage(
                    vk::ImageUsageFlags::COLOR_ATTACHMENT | vk::ImageUsageFlags::TRANSFER_DST,
                )
                .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
                .pre_transform(caps.current_transform)
                .composite_alpha(vk::CompositeAlphaFlagsKHR::OPAQUE)
                // FIFO is always there; it also keeps a still picture from using the GPU
                .present_mode(vk::PresentModeKHR::FIFO)
                .clipped(true)
                .old_swapchain(
                    old.as_ref()
                        .map_or(vk::SwapchainKHR::null(), |c| c.swapchain),
                );
            let swapchain = self
                .swapchain_fn
                .create_swapchain(&info, None)
                .map_err(GpuError::vk("vkCreateSwapchainKHR"));
            if let Some(old) = old {
                self.destroy_chain(old);
            }
            let swapchain = swapchain?;
            let images = self
                .swapchain_fn
                .get_swapchain_images(swapchain)
                .map_err(GpuError::vk("vkGetSwapchainImagesKHR"))?;
            let mut views = Vec::with_capacity(images.len());
            let mut rendered = Vec::with_capacity(images.len());
            for &image in &images {
                let view = ctx
                    .device
                    .create_image_view(
                        &vk::ImageViewCreateInfo::default()
                            .image(image)
                            .view_type(vk::ImageViewType::TYPE_2D)
                            .format(self.format.format)
                            .subresource_range(colour_range()),
                        None,
                    )
                    .map_err(GpuError::vk("vkCreateImageView"))?;
                views.push(view);
                rendered.push(
                    ctx.device
                        .create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
                        .map_err(GpuError::vk("vkCreateSemaphore"))?,
                );
            }
            self.chain = Some(Chain {
                swapchain,
                images,
                views,
                rendered,
                extent,
            });
            self.stale = false;
        }
        Ok(())
    }

    /// # Safety
    /// Nothing may still use the chain (the device is idle).
    unsafe fn destroy_chain(&self, chain: Chain) {
        // SAFETY: the caller guarantees the device is idle; every handle belongs to `chain`.
        unsafe {
            for v in chain.views {
                self.ctx.device.destroy_image_view(v, None);
            }
            for s in chain.rendered {
                self.ctx.device.destroy_semaphore(s, None);
            }
            self.swapchain_fn.destroy_swapchain(chain.swapchain, None);
        }
    }

    /// Waits until the last frame submitted has finished on the GPU (its G-buffer and images
    /// may then be rewritten or read back).
    pub fn wait_previous(&self) -> Result<()> {
        if let Some(i) = self.last {
            // SAFETY: the fence belongs to this device and is alive.
            unsafe {
                self.ctx
                    .device
                    .wait_for_fences(&[self.slots[i].fence], true, u64::MAX)
            }
            .map_err(GpuError::vk("vkWaitForFences"))?;
        }
        Ok(())
    }

    /// Draws one frame of `width` × `height` (the window's inner size in pixels) and presents
    /// it. `picture` records into the swapchain image in `TRANSFER_DST_OPTIMAL` layout;
    /// `overlay` records inside dynamic rendering on it (loaded, not cleared).
    pub fn present<P, O>(
        &mut self,
        width: u32,
        height: u32,
        picture: P,
        overlay: O,
    ) -> Result<Presented>
    where
        P: FnOnce(vk::CommandBuffer, &Target) -> Result<()>,
        O: FnOnce(vk::CommandBuffer, &Target) -> Result<()>,
    {
        if width == 0 || height == 0 {
            return Ok(Presented::Skipped);
        }
        let extent = self.extent();
        if self.stale || self.chain.is_none() || (extent.width, extent.height) != (width, height) {
            self.rebuild(width, height)?;
            if self.chain.is_none() {
                return Ok(Presented::Skipped);
            }
        }
        let slot = self.next;
        let ctx = self.ctx.clone();
        let device = &ctx.device;
        let Some(chain) = self.chain.as_ref() else {
            return Ok(Presented::Skipped);
        };
        let s = &self.slots[slot];
        // SAFETY: every handle is alive; the slot's fence guards its command buffer, which is
        // recorded only after the fence signals; the queue is used under the context's queue
        // lock (the command pool mutex that `command::submit` holds while it submits).
        unsafe {
            device
                .wait_for_fences(&[s.fence], true, u64::MAX)
                .map_err(GpuError::vk("vkWaitForFences"))?;
            let index = match self.swapchain_fn.acquire_next_image(
                chain.swapchain,
                u64::MAX,
                s.acquired,
                vk::Fence::null(),
            ) {
                Ok((i, _suboptimal)) => i as usize,
                Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                    self.stale = true;
                    return Ok(Presented::Skipped);
                }
                Err(e) => return Err(GpuError::vk("vkAcquireNextImageKHR")(e)),
            };
            device
                .reset_fences(&[s.fence])
                .map_err(GpuError::vk("vkResetFences"))?;
            let target = Target {
                image: chain.images[index],
                view: chain.views[index],
                format: self.format.format,
                extent: chain.extent,
            };
            let cmd = s.cmd;
            device
                .reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())
                .map_err(GpuError::vk("vkResetCommandBuffer"))?;
            device
                .begin_command_buffer(
                    cmd,
                    &vk::CommandBufferBeginInfo::default()
                        .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
                )
                .map_err(GpuError::vk("vkBeginCommandBuffer"))?;
            let recorded = record_frame(
                &ctx,
                cmd,
                &target,
                vk::ImageLayout::PRESENT_SRC_KHR,
                picture,
                overlay,
            );
            let ended = device
                .end_command_buffer(cmd)
                .map_err(GpuError::vk("vkEndCommandBuffer"));
            if let Err(e) = recorded.and(ended) {
                // The acquired semaphore is pending: a later acquire would fail, so start over.
                self.stale = true;
                ctx.wait_idle()?;
                self.rebuild_after_error(&ctx)?;
                return Err(e);
            }
            let waits = [s.acquired];
            let stages = [vk::PipelineStageFlags::ALL_COMMANDS];
            let signals = [chain.rendered[index]];
            let cmds = [cmd];
            let submit = [vk::SubmitInfo::default()
                .wait_semaphores(&waits)
                .wait_dst_stage_mask(&stages)
                .command_buffers(&cmds)
                .signal_semaphores(&signals)];
            let swapchains = [chain.swapchain];
            let indices = [index as u32];
            let present = vk::PresentInfoKHR::default()
                .wait_semaphores(&signals)
                .swapchains(&swapchains)
                .image_indices(&indices);
            let queue = ctx
                .command_pool
                .lock()
                .map_err(|_| GpuError::Parameter("queue lock poisoned".into()))?;
            device
                .queue_submit(ctx.queue, &submit, s.fence)
                .map_err(GpuError::vk("vkQueueSubmit"))?;
            self.last = Some(slot);
            self.next = (slot + 1) % self.slots.len();
            let shown = self.swapchain_fn.queue_present(ctx.queue, &present);
            drop(queue);
            match shown {
                Ok(false) => Ok(Presented::Shown),
                Ok(true) | Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                    self.stale = true;
                    Ok(Presented::Shown)
                }
                Err(e) => Err(GpuError::vk("vkQueuePresentKHR")(e)),
            }
        }
    }

    /// After a failed recording the slot's semaphore may be left signalled-pending: the
    /// swapchain and slots are made anew.
    fn rebuild_after_error(&mut self, ctx: &Arc<Context>) -> Result<()> {
        let extent = self.extent();
        // SAFETY: the device is idle (the caller waited); the semaphores are not in use.
        unsafe {
            for s in &mut self.slots {
                ctx.device.destroy_semaphore(s.acquired, None);
                s.acquired = ctx
                    .device
                    .create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
                    .map_err(GpuError::vk("vkCreateSemaphore"))?;
                // the failed slot's fence was reset and never submitted
                ctx.device.destroy_fence(s.fence, None);
                s.fence = ctx
                    .device
                    .create_fence(
                        &vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED),
                        None,
                    )
                    .map_err(GpuError::vk("vkCreateFence"))?;
            }
            self.last = None;
        }
        self.rebuild(extent.width, extent.height)
    }
}

impl Drop for Presenter {
    fn drop(&mut self) {
        let _ = self.ctx.wait_idle();
        // SAFETY: the device is idle; every handle was made by this presenter, the surface
        // last, while the window (`_window`) is still alive.
        unsafe {
            if let Some(chain) = self.chain.take() {
                self.destroy_chain(chain);
            }
            for s in &self.slots {
                self.ctx.device.destroy_fence(s.fence, None);
                self.ctx.device.destroy_semaphore(s.acquired, None);
            }
            if self.pool != vk::CommandPool::null() {
                self.ctx.device.destroy_command_pool(self.pool, None);
            }
            self.surface_fn.destroy_surface(self.surface, None);
        }
    }
}

/// Records a frame into `target` (any colour image with TRANSFER_DST and COLOR_ATTACHMENT
/// usage, its content discarded): `picture` with the image in TRANSFER_DST_OPTIMAL, then
/// `overlay` inside dynamic rendering on it; leaves it in `final_layout`. [`Presenter::present`]
/// records this for a swapchain image; an offscreen image (a benchmark of the window's frame)
/// takes the same path.
pub fn record_frame<P, O>(
    ctx: &Context,
    cmd: vk::CommandBuffer,
    target: &Target,
    final_layout: vk::ImageLayout,
    picture: P,
    overlay: O,
) -> Result<()>
where
    P: FnOnce(vk::CommandBuffer, &Target) -> Result<()>,
    O: FnOnce(vk::CommandBuffer, &Target) -> Result<()>,
{
    let aspect = vk::ImageAspectFlags::COLOR;
    command::image_barrier(
        ctx,
        cmd,
        target.image,
        aspect,
        vk::ImageLayout::UNDEFINED,
        vk::ImageLayout::TRANSFER_DST_OPTIMAL,
    );
    let recorded = picture(cmd, target).and_then(|()| {
        command::image_barrier(
            ctx,
            cmd,
            target.image,
            aspect,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
        );
        let attachment = [vk::RenderingAttachmentInfo::default()
            .image_view(target.view)
            .image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
            .load_op(vk::AttachmentLoadOp::LOAD)
            .store_op(vk::AttachmentStoreOp::STORE)];
        let rendering = vk::RenderingInfo::default()
            .render_area(vk::Rect2D {
                offset: vk::Offset2D::default(),
                extent: target.extent,
            })
            .layer_count(1)
            .color_attachments(&attachment);
        // SAFETY: `cmd` is recording outside rendering; the view is of the target image, now
        // in COLOR_ATTACHMENT_OPTIMAL, which has COLOR_ATTACHMENT usage.
        unsafe { ctx.device.cmd_begin_rendering(cmd, &rendering) };
        let drawn = overlay(cmd, target);
        // SAFETY: rendering was begun on `cmd` just above.
        unsafe { ctx.device.cmd_end_rendering(cmd) };
        drawn
    });
    command::image_barrier(
        ctx,
        cmd,
        target.image,
        aspect,
        vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
        final_layout,
    );
    recorded
}

fn colour_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange {
        aspect_mask: vk::ImageAspectFlags::COLOR,
        base_mip_level: 0,
        level_count: 1,
        base_array_layer: 0,
        layer_count: 1,
    }
}

/// Records a blit of `src` (in `src_layout`, `src_w` × `src_h`) onto the whole target,
/// scaled with linear filtering when the sizes differ (a window being resized).
pub fn blit_to(
    ctx: &Context,
    cmd: vk::CommandBuffer,
    src: vk::Image,
    src_layout: vk::ImageLayout,
    src_w: u32,
    src_h: u32,
    target: &Target,
) {
    let layers = vk::ImageSubresourceLayers {
        aspect_mask: vk::ImageAspectFlags::COLOR,
        mip_level: 0,
        base_array_layer: 0,
        layer_count: 1,
    };
    let corner = |w: u32, h: u32| vk::Offset3D {
        x: w as i32,
        y: h as i32,
        z: 1,
    };
    let region = [vk::ImageBlit::default()
        .src_subresource(layers)
        .src_offsets([vk::Offset3D::default(), corner(src_w, src_h)])
        .dst_subresource(layers)
        .dst_offsets([
            vk::Offset3D::default(),
            corner(target.extent.width, target.extent.height),
        ])];
    let filter = if (src_w, src_h) == (target.extent.width, target.extent.height) {
        vk::Filter::NEAREST
    } else {
        vk::Filter::LINEAR
    };
    let aspect = vk::ImageAspectFlags::COLOR;
    let read = vk::ImageLayout::TRANSFER_SRC_OPTIMAL;
    command::image_barrier(ctx, cmd, src, aspect, src_layout, read);
    // SAFETY: `cmd` is recording outside rendering; `src` has TRANSFER_SRC usage and is in
    // TRANSFER_SRC_OPTIMAL, the target image is in TRANSFER_DST_OPTIMAL with TRANSFER_DST usage.
    unsafe {
        ctx.device.cmd_blit_image(
            cmd,
            src,
            read,
            target.image,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            &region,
            filter,
        )
    };
    command::image_barrier(ctx, cmd, src, aspect, read, src_layout);
}

/// Records a clear of the whole target (in TRANSFER_DST_OPTIMAL) to `rgb` in [0, 1].
pub fn clear(ctx: &Context, cmd: vk::CommandBuffer, target: &Target, rgb: [f32; 3]) {
    let value = vk::ClearColorValue {
        float32: [rgb[0], rgb[1], rgb[2], 1.0],
    };
    // SAFETY: `cmd` is recording outside rendering; the target image is in
    // TRANSFER_DST_OPTIMAL with TRANSFER_DST usage.
    unsafe {
        ctx.device.cmd_clear_color_image(
            cmd,
            target.image,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            &value,
            &[colour_range()],
        )
    };
}
