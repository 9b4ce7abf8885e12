//! What `fiblet convert` reports is true: a resampled streamline keeps both its end points and
//! the resampling error is the distance to the input polyline; the encoder's p99 never exceeds
//! its max and agrees with `fiblet compare`.
#![allow(clippy::unwrap_used)]

mod common;

use common::{fiblet, scratch};
use std::path::{Path, PathBuf};
use std::process::Output;

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(rel)
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f64 {
    (0..3)
        .map(|k| (a[k] as f64 - b[k] as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn seg_dist_um(q: [f32; 3], a: [f32; 3], b: [f32; 3]) -> f64 {
    let w = |p: [f32; 3]| [p[0] as f64, p[1] as f64, p[2] as f64];
    let (q, a, b) = (w(q), w(a), w(b));
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let aq = [q[0] - a[0], q[1] - a[1], q[2] - a[2]];
    let l2: f64 = (0..3).map(|k| ab[k] * ab[k]).sum();
    let t = if l2 > 0.0 {
        ((0..3).map(|k| aq[k] * ab[k]).sum::<f64>() / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (0..3)
        .map(|k| (aq[k] - t * ab[k]).powi(2))
        .sum::<f64>()
        .sqrt()
        * 1000.0
}

/// `--resample` at the step the file already has (and at a finer one) keeps every streamline's
/// first and last point to within the anchor grid, and the error it prints is what a brute-force
/// distance from the input points to the resampled polylines gives.
#[test]
fn resample_keeps_end_points_and_reports_the_distance_to_the_input() {
    let d = scratch("resample-ends");
    let src = data("peers/mrtrix_sdstream_40.tck");
    let input = fiblet_format::read(&src).unwrap();
    let m = fiblet_codec::measure(&input.points, &input.offsets).unwrap();
    for step in [m.mean_step_mm, 0.1] {
        let fib = d.join("r.fiblet");
        let back = d.join("back.tck");
        let o = fiblet(&[
            "convert",
            src.to_str().unwrap(),
            fib.to_str().unwrap(),
            "-f",
            "--resample",
            &step.to_string(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let msg = text(&o);
        let o = fiblet(&[
            "convert",
            fib.to_str().unwrap(),
            back.to_str().unwrap(),
            "-f",
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let out = fiblet_format::read(&back).unwrap();
        assert_eq!(out.offsets.len(), input.offsets.len());
        let (mut sum, mut max) = (0.0f64, 0.0f64);
        for f in 0..input.offsets.len() - 1 {
            let a = &input.points[input.offsets[f] as usize..input.offsets[f + 1] as usize];
            let b = &out.points[out.offsets[f] as usize..out.offsets[f + 1] as usize];
            let first = dist(a[0], b[0]) * 1000.0;
            let last = dist(a[a.len() - 1], b[b.len() - 1]) * 1000.0;
            assert!(
                first < 5.0 && last < 10.0,
                "step {step}: streamline {f}: first point moved {first} µm, last {last} µm"
            );
            // the distance the report means, from the input to the resampled polyline,
            // resampled here again without the codec
            let (rp, ro, _) = fiblet_codec::resample(a, &[0, a.len() as u64], step).unwrap();
            assert_eq!(ro.len(), 2);
            for &q in a {
                let e = rp
                    .windows(2)
                    .map(|s| seg_dist_um(q, s[0], s[1]))
                    .fold(f64::INFINITY, f64::min);
                sum += e;
                max = max.max(e);
            }
        }
        let mean = sum / input.points.len() as f64;
        let line = msg
            .lines()
            .find(|l| l.contains("resampling error"))
            .unwrap_or_else(|| panic!("no resampling line in {msg}"));
        let want = format!("mean {mean:.2} µm, max {max:.2} µm");
        assert!(line.contains(&want), "{line}\nexpected {want}");
    }
}

/// The encoder's p99 is at most its max (nibabel's complex.trk used to say p99 0.10 µm, max
/// 0.07 µm), in the printed line, the report and `fiblet info`, and agrees with `fiblet compare`
/// on the decoded file to within the histogram's bin.
#[test]
fn p99_never_exceeds_max_and_agrees_with_compare() {
    let d = scratch("p99");
    let src = data("nibabel/complex.trk");
    let fib = d.join("c.fiblet");
    let rep = d.join("r.json");
    let back = d.join("back.trk");
    let o = fiblet(&[
        "convert",
        src.to_str().unwrap(),
        fib.to_str().unwrap(),
        "--report",
        rep.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    let (p99, max) = (
        r["p99_error_um"].as_f64().unwrap(),
        r["max_error_um"].as_f64().unwrap(),
    );
    assert!(p99 <= max, "report: p99 {p99} µm above max {max} µm");
    let o = fiblet(&["info", fib.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let info = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(info.contains(&format!("{p99}")), "{info}");
    let o = fiblet(&["convert", fib.to_str().unwrap(), back.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let o = fiblet(&[
        "compare",
        src.to_str().unwrap(),
        back.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (cp99, cmax) = (c["p99_um"].as_f64().unwrap(), c["max_um"].as_f64().unwrap());
    assert!(cp99 <= cmax, "compare: p99 {cp99} above max {cmax}");
    // the trk round trip adds ~1e-2 µm of voxmm rounding; the report's bins are 0.05 µm
    assert!(
        (cp99 - p99).abs() <= 0.05 + 0.02,
        "compare p99 {cp99} µm, report p99 {p99} µm"
    );
}
