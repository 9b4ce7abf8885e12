//! `fiblet convert --max-error UM` and the `--encoder auto` default.
#![allow(clippy::unwrap_used)]
mod common;
use common::{fiblet, scratch};
use std::path::Path;
use std::process::Output;

fn data(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(rel)
        .display()
        .to_string()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn compare_max_um(a: &str, b: &str) -> f64 {
    let o = fiblet(&["compare", a, b, "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let max = &v["max_um"];
    max.as_f64()
        .or_else(|| v["max_error_um"].as_f64())
        .unwrap_or_else(|| panic!("no max in {v}"))
}

/// A bound below the default's error is held (the decoded file within it, the report saying
/// what it cost), on a peer tool's file; the default output is unchanged by the option's
/// existence.
#[test]
fn a_bound_is_held_and_reported() {
    let d = scratch("max-error");
    let src = data("peers/dipy_det_40.tck");
    let s = |p: &Path| p.display().to_string();
    let free = d.join("free.fiblet");
    let o = fiblet(&["convert", &src, &s(&free), "-q"]);
    assert!(o.status.success(), "{}", text(&o));
    let free_max = compare_max_um(&src, &s(&free));
    let bound = (free_max * 0.9 * 100.0).round() / 100.0;
    let (out, rep) = (d.join("bound.fiblet.zst"), d.join("bound.json"));
    let o = fiblet(&[
        "convert",
        &src,
        &s(&out),
        "--max-error",
        &bound.to_string(),
        "--report",
        &s(&rep),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("held by every decoder"), "{}", text(&o));
    let max = compare_max_um(&src, &s(&out));
    assert!(
        max <= bound,
        "{max} µm beyond the bound {bound} µm (default {free_max})"
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&rep).unwrap()).unwrap();
    assert_eq!(r["max_error_bound_um"].as_f64(), Some(bound));
    assert!(r["checked_max_error_um"].as_f64().unwrap() <= bound);
    assert!(r["checked_max_error_um"].as_f64().unwrap() >= max * (1.0 - 1e-6));
    let paid = r["bytes_per_point_paid_for_bound"].as_f64().unwrap();
    let without = r["bytes_per_point_without_bound"].as_f64().unwrap();
    assert!((r["bytes_per_point"].as_f64().unwrap() - (without + paid)).abs() < 1e-9);
}

/// A bound finer than the 16-bit anchor grid of the file's box is bad input naming the file,
/// the streamline and a bound reachable; a bound that is not a positive number, one with the
/// GPU encoder and one for another output format are usage errors.
#[test]
fn bounds_that_cannot_be_held_are_errors() {
    let d = scratch("max-error-bad");
    let src = data("peers/mrtrix_tensordet_40.tck");
    let out = d.join("x.fiblet").display().to_string();
    let o = fiblet(&["convert", &src, &out, "--max-error", "0.01", "-q"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("mrtrix_tensordet_40.tck")
            && t.contains("streamline")
            && t.contains("reachable"),
        "{t}"
    );
    assert!(!Path::new(&out).exists());
    for bad in ["0", "-3", "nan"] {
        let o = fiblet(&["convert", &src, &out, &format!("--max-error={bad}")]);
        assert_eq!(o.status.code(), Some(1), "{bad}: {}", text(&o));
    }
    let o = fiblet(&[
        "convert",
        &src,
        &out,
        "--max-error",
        "20",
        "--encoder",
        "gpu",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let tck = d.join("x.tck").display().to_string();
    let o = fiblet(&["convert", &src, &tck, "--max-error", "20"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("--max-error"), "{}", text(&o));
}

/// Without `--encoder`, the file is the CPU encoder's byte for byte (whichever encoder `auto`
/// picks: on lavapipe, a CPU device, the CPU encoder; on a GPU, the GPU's search, which writes
/// the same bytes), and a `.fiblet` input is still repacked rather than re-encoded.
#[test]
fn the_default_encoder_writes_the_cpu_encoders_file() {
    let d = scratch("encoder-auto");
    let s = |p: &Path| p.display().to_string();
    let src = data("peers/mrtrix_sdstream_40.tck");
    let (a, b) = (d.join("auto.fiblet"), d.join("cpu.fiblet"));
    let o = fiblet(&["convert", &src, &s(&a), "-q"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = fiblet(&["convert", &src, &s(&b), "-q", "--encoder", "cpu"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap());
    let zst = d.join("auto.fiblet.zst");
    let o = fiblet(&["convert", &s(&a), &s(&zst)]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("not re-encoded"), "{}", text(&o));
    let o = fiblet(&["convert", &src, &s(&a), "-f", "--encoder", "fast"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
}
