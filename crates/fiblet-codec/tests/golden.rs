//! Golden bytes per bitstream version: any change of the encoding shows here.
//! Regenerate deliberately with `FIBLET_BLESS=1 cargo test -p fiblet-codec --test golden`
//! (and bump `FORMAT_VERSION` if decoders of the old bytes would now read them differently).
#![allow(clippy::unwrap_used)]
mod common;
use fiblet_codec::*;

fn stream_bytes(enc: &Encoded) -> Vec<u8> {
    let mut out = enc.header.to_bytes();
    for f in &enc.fibers {
        out.extend_from_slice(&f.to_bytes());
    }
    for w in &enc.blocks {
        out.extend_from_slice(&w.to_le_bytes());
    }
    out
}

fn check(name: &str, params: EncodeParams) {
    let (pts, offs) = common::tractogram(2024, 6, 1..130, 0.5, 12.0);
    let enc = encode(&pts, &offs, &params).unwrap();
    let bytes = stream_bytes(&enc);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("v{FORMAT_VERSION}_{name}.bin"));
    if std::env::var_os("FIBLET_BLESS").is_some() {
        std::fs::write(&path, &bytes).unwrap();
    }
    let want = std::fs::read(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (FIBLET_BLESS=1 writes it)", path.display()));
    assert_eq!(bytes.len(), want.len(), "{name}: stream size changed");
    if let Some(i) = bytes.iter().zip(&want).position(|(a, b)| a != b) {
        panic!("{name}: bitstream changed at byte {i}");
    }
    // and the golden bytes still decode to the input within the reported error
    let (dec, doffs) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
    assert_eq!(doffs, offs);
    let (_, max) = common::errors_um(&pts, &dec);
    assert!(max <= enc.report.max_error_um);
}

#[test]
fn golden_paper_v1() {
    check("paper", EncodeParams::paper());
}

#[test]
fn golden_best_v1() {
    check("best", EncodeParams::best());
}

#[test]
fn golden_best_n124_v1() {
    check(
        "best_n124",
        EncodeParams {
            points_per_fiblet: 124,
            ..EncodeParams::best()
        },
    );
}
