//! The thin Vulkan layer works on whatever device is here (lavapipe in CI).
#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

use ash::vk;
use fiblet_gpu::buffer::{Buffer, MemoryLocation};
use fiblet_gpu::testing;
use fiblet_gpu::timestamps::Timestamps;

#[test]
fn buffer_round_trip_and_timestamps() {
    let Some(ctx) = testing::context() else {
        return;
    };
    if std::env::var("FIBLET_VALIDATION").is_ok_and(|v| v == "1") {
        assert!(ctx.validation_enabled());
    }
    let data: Vec<u8> = (0..10_000u32).flat_map(|i| i.to_le_bytes()).collect();
    let buf = Buffer::device_local_with_data(
        &ctx,
        "round trip",
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC,
        &data,
    )
    .unwrap();
    assert_eq!(buf.download().unwrap(), data);
    let host = Buffer::with_data(
        &ctx,
        "host",
        vk::BufferUsageFlags::TRANSFER_SRC,
        MemoryLocation::CpuToGpu,
        &data[..16],
    )
    .unwrap();
    assert_eq!(host.read().unwrap(), &data[..16]);

    let ts = Timestamps::new(&ctx, 2).unwrap();
    fiblet_gpu::command::submit(&ctx, |cmd| {
        ts.reset(cmd);
        ts.write(cmd, vk::PipelineStageFlags2::TOP_OF_PIPE, 0);
        fiblet_gpu::command::fill_buffer(&ctx, cmd, buf.raw, 7);
        ts.write(cmd, vk::PipelineStageFlags2::BOTTOM_OF_PIPE, 1);
        Ok(())
    })
    .unwrap();
    let t = ts.read_ns().unwrap();
    assert!(t[1] >= t[0]);
    assert!(buf.download().unwrap().chunks(4).all(|w| w == [7, 0, 0, 0]));
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn unknown_device_name_is_a_clear_error() {
    let Some(_ctx) = testing::context() else {
        return;
    };
    let err = fiblet_gpu::Context::new(&fiblet_gpu::ContextDesc {
        device_name: Some("no such gpu 12345".into()),
        validation: Some(false),
        ..Default::default()
    })
    .err()
    .expect("a device named like that should not exist");
    assert!(err.to_string().contains("available"), "{err}");
}
