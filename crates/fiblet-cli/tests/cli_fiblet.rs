//! `fiblet convert` into and out of `.fiblet`, through the real binary: the error the encoder
//! reports bounds what `fiblet compare` measures, non-constant steps are refused with a
//! message naming the streamline unless `--resample` is given, and bad files exit 2.
#![allow(clippy::unwrap_used)]

use std::path::Path;
mod common;

use common::{fiblet, scratch};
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

#[test]
fn compress_decode_and_compare_agree_with_the_report() {
    let d = scratch("roundtrip");
    let src = data("dipy/tracks300.trk");
    let fib = d.join("t.fiblet").display().to_string();
    let rep = d.join("r.json").display().to_string();
    let back = d.join("back.trk").display().to_string();
    for mode in ["paper", "best"] {
        let o = fiblet(&[
            "convert", &src, &fib, "-f", "--mode", mode, "--report", &rep,
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
        assert_eq!(report["fibers"], 300);
        assert_eq!(report["points"], 14576);
        let reported_max = report["max_error_um"].as_f64().unwrap();
        assert!(reported_max > 0.0 && reported_max < 200.0, "{reported_max}");

        let o = fiblet(&["convert", &fib, &back, "-f"]);
        assert!(o.status.success(), "{}", text(&o));
        let o = fiblet(&["compare", &src, &back, "--json"]);
        assert!(o.status.success(), "{}", text(&o));
        let cmp: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let measured_max = cmp["max_um"].as_f64().unwrap();
        // the trk round trip adds ~1e-2 µm of voxmm rounding on top of the codec's error
        assert!(
            measured_max <= reported_max + 0.1,
            "{mode}: compare says {measured_max} µm, encoder reported {reported_max} µm"
        );
        assert!(measured_max > 0.0);
    }
    // the spatial header and step survive the .fiblet
    let o = fiblet(&["info", &fib, "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("RAS"), "{}", text(&o));
}

#[test]
fn non_constant_step_is_refused_unless_resampled() {
    let d = scratch("irregular");
    // MRtrix3 iFOD2 output: chords of curved arcs, steps 0.487–0.5 mm
    let src = data("peers/mrtrix_ifod2_40.tck");
    let fib = d.join("i.fiblet").display().to_string();
    let o = fiblet(&["convert", &src, &fib]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let msg = text(&o);
    assert!(msg.contains("streamline"), "{msg}");
    assert!(msg.contains("--resample"), "{msg}");
    assert!(msg.contains("mrtrix_ifod2_40.tck"), "{msg}");
    assert!(
        !Path::new(&fib).exists(),
        "a refused conversion left an output"
    );

    let o = fiblet(&["convert", &src, &fib, "--resample", "0.5"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("resampl"), "{}", text(&o));
    // an existing output is refused without -f
    let o = fiblet(&["convert", &src, &fib, "--resample", "0.5"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
}

#[test]
fn damaged_fiblet_input_exits_2_naming_the_file() {
    let d = scratch("damaged");
    let fib = d.join("t.fiblet");
    let o = fiblet(&[
        "convert",
        &data("dipy/tracks300.trk"),
        &fib.display().to_string(),
        "--points-per-fiblet",
        "32",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let bytes = std::fs::read(&fib).unwrap();
    let cut = d.join("cut.fiblet");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = d.join("x.tck");
    let o = fiblet(&[
        "convert",
        &cut.display().to_string(),
        &out.display().to_string(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("cut.fiblet"), "{}", text(&o));
    assert!(!out.exists());
}

/// `.tck`/`.trk` inputs are encoded in two streamed passes; the file must hold exactly what
/// `fiblet_codec::encode` makes of the whole tractogram, also across reader chunks.
#[test]
fn streamed_compression_equals_whole_file_encoding() {
    let d = scratch("streamed");
    let tck = d.join("s.tck").display().to_string();
    // ~1.3 M points: more than one reader chunk (2^20 points)
    let o = fiblet(&[
        "synth", "-o", &tck, "--fibers", "1500", "--step", "0.1", "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let cases = [
        (tck.clone(), fiblet_codec::EncodeParams::paper(), "paper"),
        (
            data("dipy/tracks300.trk"),
            fiblet_codec::EncodeParams::best(),
            "best",
        ),
    ];
    for (src, params, mode) in cases {
        let fib = d.join(format!("{mode}.fiblet"));
        let o = fiblet(&[
            "convert",
            &src,
            &fib.display().to_string(),
            "--mode",
            mode,
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let t = fiblet_format::read(Path::new(&src)).unwrap();
        if mode == "paper" {
            assert!(
                t.n_points() > 1 << 20,
                "{} points: one chunk only",
                t.n_points()
            );
        }
        let whole = fiblet_codec::encode(&t.points, &t.offsets, &params).unwrap();
        let f = fiblet_format::fiblet_file::FibletFile::open(&fib).unwrap();
        assert_eq!(f.header, whole.header, "{mode}");
        assert!(f.blocks() == whole.blocks, "{mode}: blocks differ");
        assert_eq!(f.fibers(), whole.fibers, "{mode}");
        assert!((f.report.max_error_um - whole.report.max_error_um).abs() < 1e-9);
    }
}

/// `--encoder gpu` writes the CPU encoder's file byte for byte, in both modes, streamed over
/// several reader chunks (`.tck`) and whole (`.vtk`); a beam wider than the GPU keeps is a
/// usage error.
#[test]
fn gpu_encoder_writes_the_cpu_encoders_file() {
    let d = scratch("gpu-encoder");
    let tck = d.join("s.tck").display().to_string();
    let o = fiblet(&[
        "synth", "-o", &tck, "--fibers", "1500", "--step", "0.1", "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let vtk = d.join("s.vtk").display().to_string();
    let o = fiblet(&["convert", &data("dipy/tracks300.trk"), &vtk, "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    for (src, mode) in [(&tck, "paper"), (&vtk, "paper"), (&vtk, "best")] {
        let mut files = Vec::new();
        for encoder in ["cpu", "gpu"] {
            let out = d.join(format!("{encoder}.fiblet")).display().to_string();
            let o = fiblet(&[
                "convert",
                src,
                &out,
                "--mode",
                mode,
                "--encoder",
                encoder,
                "--quiet",
                "-f",
            ]);
            if o.status.code() == Some(3) {
                assert!(
                    std::env::var("CI").map_or(true, |v| v != "true"),
                    "CI=true but no usable Vulkan device: {}",
                    text(&o)
                );
                eprintln!("skipping: {}", text(&o));
                return;
            }
            assert!(o.status.success(), "{encoder}: {}", text(&o));
            files.push(std::fs::read(&out).unwrap());
        }
        assert!(
            files[0] == files[1],
            "{src} {mode}: the GPU encoder's file differs"
        );
    }
    let o = fiblet(&[
        "convert",
        &vtk,
        &d.join("wide.fiblet").display().to_string(),
        "--encoder",
        "gpu",
        "--beam",
        "9",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("beam"), "{}", text(&o));
}

#[test]
fn archive_output_reads_back_like_the_plain_file() {
    let d = scratch("archive");
    let src = data("dipy/tracks300.trk");
    let (fib, zst) = (d.join("t.fiblet"), d.join("t.fiblet.zst"));
    let (back, back_z) = (d.join("back.tck"), d.join("back-z.tck"));
    let s = |p: &std::path::Path| p.display().to_string();
    let o = fiblet(&["convert", &src, &s(&fib), "-f", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = fiblet(&[
        "convert",
        &src,
        &s(&zst),
        "-f",
        "--quiet",
        "--zstd-level",
        "5",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        &std::fs::read(&zst).unwrap()[..4],
        &[0x28, 0xB5, 0x2F, 0xFD]
    );
    assert!(std::fs::metadata(&zst).unwrap().len() < std::fs::metadata(&fib).unwrap().len());
    for (from, to) in [(&fib, &back), (&zst, &back_z)] {
        let o = fiblet(&["convert", &s(from), &s(to), "-f", "--quiet"]);
        assert!(o.status.success(), "{}", text(&o));
    }
    assert!(std::fs::read(&back).unwrap() == std::fs::read(&back_z).unwrap());
    // info shows the codec, the sizes and the encoder's report of either file
    for (file, archive) in [(&fib, false), (&zst, true)] {
        let o = fiblet(&["info", &s(file), "--json"]);
        assert!(o.status.success(), "{}", text(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let c = &v["fiblet"];
        assert_eq!(c["mode"], "best");
        assert_eq!(c["points_per_fiblet"], 60);
        assert_eq!(c["archive"], archive);
        assert_eq!(
            c["file_bytes"].as_u64().unwrap() < c["container_bytes"].as_u64().unwrap(),
            archive
        );
        let mean = c["encoder_report"]["mean_error_um"].as_f64().unwrap();
        assert!(mean > 0.0 && mean < 50.0, "{mean}");
    }
    let o = fiblet(&["info", &src, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["fiblet"].is_null());
    // .fiblet -> .fiblet.zst -> .fiblet packs and unpacks the same container, byte for byte;
    // an encoder option re-encodes instead (the decoded steps are no longer constant across
    // blocks, hence the resampling)
    let (packed, unpacked, paper) = (
        d.join("p.fiblet.zst"),
        d.join("u.fiblet"),
        d.join("paper.fiblet"),
    );
    let o = fiblet(&["convert", &s(&fib), &s(&packed), "-f", "--zstd-level", "3"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("not re-encoded"), "{}", text(&o));
    let o = fiblet(&["convert", &s(&packed), &s(&unpacked), "-f", "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(std::fs::read(&unpacked).unwrap() == std::fs::read(&fib).unwrap());
    let o = fiblet(&[
        "convert",
        &s(&packed),
        &s(&paper),
        "-f",
        "--quiet",
        "--points-per-fiblet",
        "32",
        "--resample",
        "0.9",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = fiblet(&["info", &s(&paper), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["fiblet"]["points_per_fiblet"], 32);
    // a zstd level needs an archive output
    let o = fiblet(&["convert", &src, &s(&fib), "-f", "--zstd-level", "5"]);
    assert!(!o.status.success());
    assert!(text(&o).contains(".fiblet.zst"), "{}", text(&o));
}
