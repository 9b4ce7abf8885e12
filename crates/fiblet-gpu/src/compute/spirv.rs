//! Sets the default value of SPIR-V specialization constants by patching the module's words.
//!
//! The compute rasterizer specialises its decode for the subgroup width and the points per
//! fiblet (register arrays sized by them). A driver uses an `OpSpecConstant`'s literal when no
//! `VkSpecializationInfo` entry overrides it, so rewriting that literal is a specialisation that
//! needs nothing from the pipeline layer.

use crate::error::{GpuError, Result};

const MAGIC: u32 = 0x0723_0203;
const OP_DECORATE: u32 = 71;
const OP_SPEC_CONSTANT: u32 = 50;
const DECORATION_SPEC_ID: u32 = 1;

/// Returns `spv` with the 32-bit specialization constants `(spec id, value)` set; every id must
/// exist in the module.
pub fn specialize(spv: &[u8], values: &[(u32, u32)]) -> Result<Vec<u8>> {
    let bad = |what: &str| GpuError::Parameter(format!("specializing SPIR-V: {what}"));
    if !spv.chunks_exact(4).remainder().is_empty() || spv.len() < 20 {
        return Err(bad("not a whole number of words"));
    }
    let mut words: Vec<u32> = spv
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    if words[0] != MAGIC {
        return Err(bad("no SPIR-V magic number (or not little-endian)"));
    }
    // Pass 1: result id of each wanted spec id.
    let mut targets: Vec<(u32, u32, bool)> = Vec::new(); // (result id, value, patched)
    let mut at = 5;
    while at < words.len() {
        let count = (words[at] >> 16) as usize;
        let op = words[at] & 0xFFFF;
        if count == 0 || at + count > words.len() {
            return Err(bad("truncated instruction"));
        }
        if op == OP_DECORATE && count >= 4 && words[at + 2] == DECORATION_SPEC_ID {
            if let Some(&(_, v)) = values.iter().find(|(id, _)| *id == words[at + 3]) {
                targets.push((words[at + 1], v, false));
            }
        }
        at += count;
    }
    if targets.len() != values.len() {
        return Err(bad("a specialization id is not in the module"));
    }
    // Pass 2: rewrite the literal of each OpSpecConstant (32-bit: exactly 4 words).
    let mut at = 5;
    while at < words.len() {
        let count = (words[at] >> 16) as usize;
        let op = words[at] & 0xFFFF;
        if op == OP_SPEC_CONSTANT && count == 4 {
            if let Some(t) = targets.iter_mut().find(|t| t.0 == words[at + 2]) {
                words[at + 3] = t.1;
                t.2 = true;
            }
        }
        at += count;
    }
    if targets.iter().any(|t| !t.2) {
        return Err(bad(
            "a specialization id does not name a 32-bit OpSpecConstant",
        ));
    }
    Ok(words.iter().flat_map(|w| w.to_le_bytes()).collect())
}

/// The default value of spec constant `id` (for tests and error messages).
pub fn spec_constant(spv: &[u8], id: u32) -> Option<u32> {
    let words: Vec<u32> = spv
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut target = None;
    let mut at = 5;
    while at < words.len() {
        let count = (words[at] >> 16) as usize;
        if count == 0 || at + count > words.len() {
            return None;
        }
        let op = words[at] & 0xFFFF;
        if op == OP_DECORATE
            && count >= 4
            && words[at + 2] == DECORATION_SPEC_ID
            && words[at + 3] == id
        {
            target = Some(words[at + 1]);
        }
        if op == OP_SPEC_CONSTANT && count == 4 && Some(words[at + 2]) == target {
            return Some(words[at + 3]);
        }
        at += count;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patches_the_raster_shader_constants() {
        let spv = super::super::shaders::COMPUTE_RASTER;
        assert_eq!(spec_constant(spv, 0), Some(32));
        assert_eq!(spec_constant(spv, 1), Some(60));
        let out = specialize(spv, &[(0, 8), (1, 124)]).expect("both ids exist");
        assert_eq!(out.len(), spv.len());
        assert_eq!(spec_constant(&out, 0), Some(8));
        assert_eq!(spec_constant(&out, 1), Some(124));
        assert!(specialize(spv, &[(9, 1)]).is_err());
        assert!(specialize(&spv[..spv.len() - 2], &[(0, 8)]).is_err());
    }
}
