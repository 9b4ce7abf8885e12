//! Helpers for tests on a real device (lavapipe in CI). Not part of the stable API.

use std::sync::Arc;

use crate::context::{Context, ContextDesc};
use crate::error::GpuError;

/// A device for a test, with validation on when the layer is installed (set
/// `FIBLET_VALIDATION=0` to turn it off). Returns `None` (test skipped) when there is no Vulkan,
/// except under `CI=true`, where a missing device or validation layer fails the test.
pub fn context() -> Option<Arc<Context>> {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let wanted = std::env::var("FIBLET_VALIDATION").map_or(true, |v| v != "0");
    let device_name = std::env::var("FIBLET_TEST_DEVICE").ok();
    let open = |validation| {
        Context::new(&ContextDesc {
            device_name: device_name.clone(),
            validation: Some(validation),
            ..Default::default()
        })
    };
    let result = match open(wanted) {
        Err(GpuError::MissingFeature { feature, .. })
            if feature.contains("VK_LAYER_KHRONOS_validation")
                && std::env::var("FIBLET_VALIDATION").is_err()
                && !ci =>
        {
            open(false)
        }
        other => other,
    };
    match result {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if ci {
                panic!("CI=true but no usable Vulkan device: {e}");
            }
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}

/// Fails the test with every validation message gathered so far.
pub fn assert_no_validation_messages(ctx: &Context) {
    let messages = ctx.take_validation_messages();
    assert!(
        messages.is_empty(),
        "validation messages:\n{}",
        messages.join("\n")
    );
}
