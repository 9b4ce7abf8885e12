//! The `.fiblet` container reader on mutated files whose checksums are recomputed first, so
//! that mutations get past the CRC-32 checks to the layout checks and the block decoder.
//! Ok or Err, never panic; an Ok result is self-consistent.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

/// Recomputes each section's CRC-32 listed in the footer (where the section lies inside the
/// file) and the footer's own length and CRC-32 in the fixed header. Inputs whose footer is
/// not JSON go through unchanged.
fn reseal(mut b: Vec<u8>) -> Vec<u8> {
    if b.len() < 48 {
        return b;
    }
    let foff = u64::from_le_bytes(b[16..24].try_into().expect("8 bytes"));
    if foff < 48 || foff > b.len() as u64 {
        return b;
    }
    let foff = foff as usize;
    let Ok(mut footer) = serde_json::from_slice::<serde_json::Value>(&b[foff..]) else {
        return b;
    };
    if let Some(sections) = footer.get_mut("sections").and_then(|s| s.as_array_mut()) {
        for s in sections {
            let at = |k: &str| s.get(k).and_then(|v| v.as_u64());
            let (Some(o), Some(l)) = (at("offset"), at("len")) else {
                continue;
            };
            if o.checked_add(l).is_some_and(|e| e <= foff as u64) {
                let crc = crc32fast::hash(&b[o as usize..(o + l) as usize]);
                s["crc32"] = crc.into();
            }
        }
    }
    let Ok(f) = serde_json::to_vec(&footer) else {
        return b;
    };
    b.truncate(foff);
    b.extend_from_slice(&f);
    b[24..32].copy_from_slice(&(f.len() as u64).to_le_bytes());
    b[32..36].copy_from_slice(&crc32fast::hash(&f).to_le_bytes());
    b
}

fuzz_target!(|data: &[u8]| {
    common::fiblet_checked(reseal(data.to_vec()));
});
