//! Option values, through the real binary: an invalid value is a usage error (exit 1) that
//! names the option, before any input is read or device opened; negative numbers reach the
//! value check instead of being taken for flags.
#![allow(clippy::unwrap_used)]

mod common;

use common::{fiblet, scratch};
use std::path::Path;
use std::process::Output;

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn src() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/peers/mrtrix_sdstream_40.tck")
        .display()
        .to_string()
}

fn usage_error(o: &Output, needle: &str) {
    assert_eq!(o.status.code(), Some(1), "{}", text(o));
    assert!(
        text(o).contains(needle),
        "expected {needle:?} in {}",
        text(o)
    );
}

#[test]
fn invalid_render_values_are_usage_errors() {
    let d = scratch("args-render");
    let png = d.join("x.png").display().to_string();
    for zoom in ["0", "-2", "nan", "inf", "-inf"] {
        let o = fiblet(&["render", &src(), "-o", &png, "--zoom", zoom]);
        usage_error(&o, "--zoom");
    }
    for size in ["0x0", "0x100", "100000x10"] {
        let o = fiblet(&["render", &src(), "-o", &png, "--size", size]);
        usage_error(&o, "--size");
    }
    let o = fiblet(&["render", &src(), "-o", &png, "--size", "20000x10"]);
    usage_error(&o, "16384");
    let o = fiblet(&["render", &src(), "-o", &png, "--azimuth", "nan"]);
    usage_error(&o, "--azimuth");
    let jpg = d.join("x.jpg").display().to_string();
    let o = fiblet(&["render", &src(), "-o", &jpg]);
    usage_error(&o, ".png");
    assert!(std::fs::read_dir(&d).unwrap().next().is_none());
}

#[test]
fn negative_numbers_reach_the_value_check() {
    let d = scratch("args-negative");
    let tck = d.join("s.tck").display().to_string();
    let o = fiblet(&["synth", "-o", &tck, "--step", "-1"]);
    usage_error(&o, "step -1");
    let o = fiblet(&["synth", "-o", &tck, "--max-angle", "-5"]);
    usage_error(&o, "angle -5");
    let fib = d.join("s.fiblet").display().to_string();
    for step in ["-1", "0", "nan"] {
        let o = fiblet(&["convert", &src(), &fib, "--resample", step]);
        usage_error(&o, "--resample");
    }
    let o = fiblet(&[
        "convert",
        &src(),
        &format!("{fib}.zst"),
        "--zstd-level",
        "-3",
    ]);
    assert!(!text(&o).contains("unexpected argument"), "{}", text(&o));
    assert!(std::fs::read_dir(&d).unwrap().all(|e| {
        let n = e.unwrap().file_name();
        !n.to_string_lossy().starts_with('.')
    }));
}
