//! The step check tolerates the input's own coordinate precision: our own decoded output and
//! a float16-position TRX compress again; a really irregular step is refused with a message
//! naming the command line's options, and `--irregular-step encode` encodes it anyway with its
//! error reported.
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

fn data(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(rel)
        .display()
        .to_string()
}

#[test]
fn our_own_decoded_output_compresses_again() {
    let d = scratch("reencode-own");
    let p = |n: &str| d.join(n).display().to_string();
    for mode in ["paper", "best"] {
        let o = fiblet(&[
            "synth",
            "-o",
            &p("s.fiblet"),
            "--fibers",
            "300",
            "--mode",
            mode,
            "-q",
            "-f",
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let o = fiblet(&["convert", &p("s.fiblet"), &p("s.tck"), "-q", "-f"]);
        assert!(o.status.success(), "{}", text(&o));
        for again in ["paper", "best"] {
            let o = fiblet(&[
                "convert",
                &p("s.tck"),
                &p("again.fiblet"),
                "--mode",
                again,
                "-f",
            ]);
            assert!(o.status.success(), "{mode} → tck → {again}: {}", text(&o));
        }
    }
}

/// float32 → float16 bits, round to nearest (normal numbers; tiny ones flush to 0).
fn f16_bits(x: f32) -> u16 {
    if x.abs() < 6.2e-5 {
        return 0;
    }
    let b = x.to_bits();
    let sign = ((b >> 16) & 0x8000) as u16;
    let mut exp = ((b >> 23) & 0xff) as i32 - 127 + 15;
    let mut m = ((b & 0x7f_ffff) + 0x1000) >> 13;
    if m == 0x400 {
        m = 0;
        exp += 1;
    }
    assert!((1..31).contains(&exp), "{x} out of float16 range");
    sign | ((exp as u16) << 10) | m as u16
}

#[test]
fn a_float16_trx_compresses() {
    let d = scratch("reencode-f16");
    let src = fiblet_format::read(Path::new(&data("peers/dipy_det_40.trx"))).unwrap();
    let trx = d.join("half.trx");
    std::fs::create_dir(&trx).unwrap();
    let header = serde_json::json!({
        "DIMENSIONS": [64, 48, 40],
        "VOXEL_TO_RASMM": [[1.0, 0.0, 0.0, -32.0], [0.0, 1.0, 0.0, -24.0],
                           [0.0, 0.0, 1.0, -20.0], [0.0, 0.0, 0.0, 1.0]],
        "NB_VERTICES": src.points.len(),
        "NB_STREAMLINES": src.offsets.len() - 1,
    });
    std::fs::write(trx.join("header.json"), header.to_string()).unwrap();
    let pos: Vec<u8> = src
        .points
        .iter()
        .flat_map(|p| p.iter().flat_map(|&x| f16_bits(x).to_le_bytes()))
        .collect();
    std::fs::write(trx.join("positions.3.float16"), pos).unwrap();
    let offs: Vec<u8> = src.offsets[..src.offsets.len() - 1]
        .iter()
        .flat_map(|&o| (o as i64).to_le_bytes())
        .collect();
    std::fs::write(trx.join("offsets.int64"), offs).unwrap();
    let out = d.join("half.fiblet").display().to_string();
    let rep = d.join("r.json").display().to_string();
    let o = fiblet(&["convert", trx.to_str().unwrap(), &out, "--report", &rep]);
    assert!(o.status.success(), "{}", text(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    assert_eq!(r["fibers"], 40);
}

#[test]
fn an_irregular_step_is_refused_naming_options_or_encoded_on_request() {
    let d = scratch("reencode-irregular");
    let src = data("peers/mrtrix_ifod2_40.tck");
    let out = d.join("i.fiblet").display().to_string();
    let o = fiblet(&["convert", &src, &out]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let msg = text(&o);
    assert!(
        msg.contains("--resample") && msg.contains("--irregular-step encode"),
        "{msg}"
    );
    assert!(!msg.contains("Irregular::"), "names a library API: {msg}");
    assert!(!Path::new(&out).exists());
    let rep = d.join("r.json").display().to_string();
    let o = fiblet(&[
        "convert",
        &src,
        &out,
        "--irregular-step",
        "encode",
        "--report",
        &rep,
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("error mean"), "{}", text(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    assert!(r["max_error_um"].as_f64().unwrap() > 0.0);
    assert!(r["flagged_streamlines"].as_u64().unwrap() > 0);
    let o = fiblet(&["convert", &src, &out, "-f", "--irregular-step", "sometimes"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
}
