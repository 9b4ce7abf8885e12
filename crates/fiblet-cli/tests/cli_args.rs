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

/// The same fault gives the same exit status and one message in every command: a missing
/// input and a folder given as input are bad input (2), an unknown extension a usage error.
#[test]
fn the_same_fault_has_the_same_exit_code_in_every_command() {
    let d = scratch("args-faults");
    let missing = d.join("nope.tck").display().to_string();
    let folder = d.join("adir").display().to_string();
    std::fs::create_dir(&folder).unwrap();
    let png = d.join("x.png").display().to_string();
    let out = d.join("x.tck").display().to_string();
    let s = src();
    for input in [&missing, &folder] {
        for args in [
            vec!["info", input.as_str()],
            vec!["convert", input.as_str(), out.as_str()],
            vec!["compare", input.as_str(), s.as_str()],
            vec!["compare", s.as_str(), input.as_str()],
            vec!["render", input.as_str(), "-o", png.as_str()],
        ] {
            let o = fiblet(&args);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
            let msg = String::from_utf8_lossy(&o.stderr).to_string();
            assert_eq!(msg.lines().count(), 1, "{args:?}: {msg}");
            assert_eq!(msg.matches(input.as_str()).count(), 1, "{args:?}: {msg}");
            assert!(!msg.contains("os error"), "{args:?}: {msg}");
        }
    }
    let o = fiblet(&["convert", &src(), &d.join("x.jpg").display().to_string()]);
    usage_error(&o, "x.jpg");
    let o = fiblet(&["render", "-", "-o", &png]);
    usage_error(&o, "not supported");
}

/// An option that does not apply to the chosen output fails the same way for each.
#[test]
fn options_that_do_not_apply_are_usage_errors() {
    let d = scratch("args-applicable");
    let tck = d.join("x.tck").display().to_string();
    let vtk = d.join("x.vtk").display().to_string();
    let nii = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/peers/mask.nii.gz")
        .display()
        .to_string();
    for (args, option) in [
        (vec!["--mode", "paper"], "--mode"),
        (vec!["--resample", "0.5"], "--resample"),
        (vec!["--report", "r.json"], "--report"),
        (vec!["--vtk-ascii"], "--vtk-ascii"),
        (vec!["--reference", nii.as_str()], "--reference"),
    ] {
        let s = src();
        let mut a = vec!["convert", s.as_str(), tck.as_str()];
        a.extend(args);
        let o = fiblet(&a);
        usage_error(&o, option);
    }
    let o = fiblet(&["convert", &src(), &vtk, "--strict-reference"]);
    usage_error(&o, "--strict-reference");
    let o = fiblet(&[
        "render",
        &src(),
        "-o",
        &d.join("x.png").display().to_string(),
        "--pipeline",
        "lines",
        "--culling",
        "paper",
    ]);
    usage_error(&o, "--culling paper");
    let o = fiblet(&["synth", "-o", &tck, "--beam", "2"]);
    usage_error(&o, "--beam");
    assert!(std::fs::read_dir(&d).unwrap().next().is_none());
}

/// A tiny NIfTI-1 image: `dims` voxels of 1 mm, voxel (0,0,0) at the origin.
fn tiny_nifti(path: &Path, dims: [i16; 3]) {
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    let dim = [3i16, dims[0], dims[1], dims[2], 1, 1, 1, 1];
    for (i, v) in dim.iter().enumerate() {
        h[40 + 2 * i..42 + 2 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[70..72].copy_from_slice(&2i16.to_le_bytes()); // uint8
    h[72..74].copy_from_slice(&8i16.to_le_bytes());
    for (i, v) in [1f32, 1.0, 1.0, 1.0].iter().enumerate() {
        h[76 + 4 * i..80 + 4 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[254..256].copy_from_slice(&1i16.to_le_bytes()); // sform_code
    let rows = [
        [1f32, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];
    for (r, row) in rows.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            let at = 280 + 16 * r + 4 * c;
            h[at..at + 4].copy_from_slice(&v.to_le_bytes());
        }
    }
    h[344..348].copy_from_slice(b"n+1\0");
    let n = (dims[0] as usize) * (dims[1] as usize) * (dims[2] as usize);
    h.extend(std::iter::repeat_n(0u8, n));
    std::fs::write(path, h).unwrap();
}

/// A --reference whose volume does not hold the streamlines is a warning (scilpy's), or an
/// error with --strict-reference that leaves no output; one that holds them is silent.
#[test]
fn a_reference_that_does_not_contain_the_streamlines_is_named() {
    let d = scratch("args-reference");
    let small = d.join("small.nii");
    tiny_nifti(&small, [2, 2, 2]);
    let trk = d.join("x.trk").display().to_string();
    let o = fiblet(&[
        "convert",
        &src(),
        &trk,
        "--reference",
        small.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("outside the volume") && text(&o).contains("--strict-reference"),
        "{}",
        text(&o)
    );
    let trk2 = d.join("y.trk").display().to_string();
    let o = fiblet(&[
        "convert",
        &src(),
        &trk2,
        "--reference",
        small.to_str().unwrap(),
        "--strict-reference",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!Path::new(&trk2).exists());
    let big = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/peers/mask.nii.gz")
        .display()
        .to_string();
    let o = fiblet(&[
        "convert",
        &src(),
        &trk2,
        "--reference",
        &big,
        "--strict-reference",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!text(&o).contains("outside the volume"), "{}", text(&o));
}

/// `--reference` reads an MRtrix `.mif` header: the same `.trk` as with the NIfTI image it
/// describes; an unknown reference lists every accepted extension.
#[test]
fn a_mif_reference_gives_the_same_header_as_the_nifti() {
    let d = scratch("args-mif");
    let mif = d.join("mask.mif");
    std::fs::write(
        &mif,
        "mrtrix image\ndim: 64,48,40\nvox: 1,1,1\nlayout: +0,+1,+2\ndatatype: UInt8\n\
         transform: 1,0,0,-32\ntransform: 0,1,0,-24\ntransform: 0,0,1,-20\nfile: . 256\nEND\n",
    )
    .unwrap();
    let nii = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/peers/mask.nii.gz")
        .display()
        .to_string();
    let (a, b) = (d.join("a.trk"), d.join("b.trk"));
    let o = fiblet(&[
        "convert",
        &src(),
        a.to_str().unwrap(),
        "--reference",
        mif.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = fiblet(&["convert", &src(), b.to_str().unwrap(), "--reference", &nii]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap());
    let txt = d.join("ref.txt");
    std::fs::write(&txt, "x").unwrap();
    let o = fiblet(&[
        "convert",
        &src(),
        d.join("c.trk").to_str().unwrap(),
        "--reference",
        txt.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    for ext in [".nii", ".nii.gz", ".mif", ".mif.gz", ".trk", ".trx"] {
        assert!(text(&o).contains(ext), "{ext}: {}", text(&o));
    }
}
