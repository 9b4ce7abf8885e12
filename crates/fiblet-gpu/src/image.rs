//! 2D images (render targets, storage images) with one view each.

use std::sync::Arc;

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;

use crate::buffer::{Buffer, BufferDesc};
use crate::context::Context;
use crate::error::{GpuError, Result};
use crate::map;

/// The copy of all of one mip-0, one-layer 2D image to or from a buffer, rows tightly packed
/// top to bottom.
pub fn whole_image_copy(
    aspect_mask: vk::ImageAspectFlags,
    width: u32,
    height: u32,
) -> vk::BufferImageCopy {
    vk::BufferImageCopy {
        buffer_offset: 0,
        buffer_row_length: 0,
        buffer_image_height: 0,
        image_subresource: vk::ImageSubresourceLayers {
            aspect_mask,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        },
        image_offset: vk::Offset3D::default(),
        image_extent: vk::Extent3D {
            width,
            height,
            depth: 1,
        },
    }
}

/// What image to make.
#[derive(Clone, Debug)]
pub struct ImageDesc<'a> {
    pub name: &'a str,
    pub format: vk::Format,
    pub width: u32,
    pub height: u32,
    pub usage: vk::ImageUsageFlags,
}

/// A device-local 2D image with a view of its one mip level; freed on drop.
pub struct Image {
    pub raw: vk::Image,
    pub view: vk::ImageView,
    pub format: vk::Format,
    pub width: u32,
    pub height: u32,
    /// Bytes of device memory the image uses (for the VRAM report).
    pub bytes: u64,
    allocation: Option<Allocation>,
    ctx: Arc<Context>,
}

impl Image {
    pub fn new(ctx: &Arc<Context>, desc: &ImageDesc<'_>) -> Result<Image> {
        if desc.width == 0 || desc.height == 0 {
            return Err(GpuError::Parameter(format!(
                "image {:?} of size 0",
                desc.name
            )));
        }
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(desc.format)
            .extent(vk::Extent3D {
                width: desc.width,
                height: desc.height,
                depth: 1,
            })
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(desc.usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        // SAFETY: the device is alive; on each failure path everything created so far is
        // destroyed; on success `Drop` destroys view, image and memory in that order.
        unsafe {
            let raw = ctx
                .device
                .create_image(&info, None)
                .map_err(GpuError::vk("vkCreateImage"))?;
            let requirements = ctx.device.get_image_memory_requirements(raw);
            let allocation = ctx
                .allocator
                .lock()
                .map_err(|_| GpuError::Parameter("allocator lock poisoned".into()))?
                .allocate(&AllocationCreateDesc {
                    name: desc.name,
                    requirements,
                    location: MemoryLocation::GpuOnly,
                    linear: false,
                    allocation_scheme: AllocationScheme::GpuAllocatorManaged,
                });
            let allocation = match allocation {
                Ok(a) => a,
                Err(source) => {
                    ctx.device.destroy_image(raw, None);
                    return Err(GpuError::Alloc {
                        what: format!("image {:?}", desc.name),
                        source,
                    });
                }
            };
            let bound = ctx
                .device
                .bind_image_memory(raw, allocation.memory(), allocation.offset());
            let view = bound.and_then(|_| {
                let view_info = vk::ImageViewCreateInfo::default()
                    .image(raw)
                    .view_type(vk::ImageViewType::TYPE_2D)
                    .format(desc.format)
                    .subresource_range(vk::ImageSubresourceRange {
                        aspect_mask: map::format_aspect(desc.format),
                        base_mip_level: 0,
                        level_count: 1,
                        base_array_layer: 0,
                        layer_count: 1,
                    });
                ctx.device.create_image_view(&view_info, None)
            });
            let view = match view {
                Ok(v) => v,
                Err(e) => {
                    ctx.device.destroy_image(raw, None);
                    if let Ok(mut a) = ctx.allocator.lock() {
                        let _ = a.free(allocation);
                    }
                    return Err(GpuError::vk("vkBindImageMemory/vkCreateImageView")(e));
                }
            };
            Ok(Image {
                raw,
                view,
                format: desc.format,
                width: desc.width,
                height: desc.height,
                bytes: requirements.size,
                allocation: Some(allocation),
                ctx: ctx.clone(),
            })
        }
    }

    pub fn aspect(&self) -> vk::ImageAspectFlags {
        map::format_aspect(self.format)
    }

    /// Records a copy of the whole image (in `TRANSFER_SRC_OPTIMAL`) into `buffer`, rows tightly
    /// packed top to bottom.
    pub fn record_copy_to_buffer(&self, cmd: vk::CommandBuffer, buffer: &Buffer) {
        let region = [whole_image_copy(self.aspect(), self.width, self.height)];
        // SAFETY: `cmd` is recording; the caller put the image in TRANSFER_SRC_OPTIMAL and made
        // `buffer` at least width × height × texel bytes long (see `download`).
        unsafe {
            self.ctx.device.cmd_copy_image_to_buffer(
                cmd,
                self.raw,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                buffer.raw,
                &region,
            )
        };
    }

    /// Reads the whole image back, rows top to bottom. The image must be in `layout` (left in
    /// it afterwards) and created with `TRANSFER_SRC`.
    pub fn download(&self, layout: vk::ImageLayout) -> Result<Vec<u8>> {
        let texel = map::format_texel_bytes(self.format)
            .ok_or_else(|| GpuError::Parameter(format!("download of format {:?}", self.format)))?;
        let size = u64::from(self.width) * u64::from(self.height) * u64::from(texel);
        let staging = Buffer::new(
            &self.ctx,
            &BufferDesc {
                name: "image readback",
                size,
                usage: vk::BufferUsageFlags::TRANSFER_DST,
                location: MemoryLocation::GpuToCpu,
            },
        )?;
        let ctx = &self.ctx;
        crate::command::submit(ctx, |cmd| {
            let aspect = self.aspect();
            crate::command::image_barrier(
                ctx,
                cmd,
                self.raw,
                aspect,
                layout,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            );
            self.record_copy_to_buffer(cmd, &staging);
            crate::command::image_barrier(
                ctx,
                cmd,
                self.raw,
                aspect,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                layout,
            );
            Ok(())
        })?;
        Ok(staging.read()?.to_vec())
    }

    pub fn descriptor(&self, layout: vk::ImageLayout) -> vk::DescriptorImageInfo {
        vk::DescriptorImageInfo {
            sampler: vk::Sampler::null(),
            image_view: self.view,
            image_layout: layout,
        }
    }
}

impl Drop for Image {
    fn drop(&mut self) {
        // SAFETY: no submission using the image is in flight (every `submit` waits).
        unsafe {
            self.ctx.device.destroy_image_view(self.view, None);
            self.ctx.device.destroy_image(self.raw, None);
        }
        if let (Some(a), Ok(mut alloc)) = (self.allocation.take(), self.ctx.allocator.lock()) {
            let _ = alloc.free(a);
        }
    }
}
