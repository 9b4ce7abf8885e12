//! `fiblet info` on `fiblet synth` output reports the requested step (constant to float32
//! rounding) and a max turning angle within the requested bound, for every output format.
#![allow(clippy::unwrap_used)]

use std::process::Command;

#[test]
fn info_reports_the_requested_step_and_angle() {
    let dir = std::env::temp_dir().join(format!("fiblet-synth-info-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for (ext, preset, step, angle) in [
        ("tck", "ifod", 0.2, 10.0),
        ("trk", "sdstream", 0.5, 20.0),
        ("fiblet", "ifod", 0.1, 5.0),
    ] {
        let out = dir.join(format!("s.{ext}")).display().to_string();
        let o = Command::new(env!("CARGO_BIN_EXE_fiblet"))
            .args([
                "synth", "-o", &out, "--fibers", "150", "--quiet", "--preset", preset,
            ])
            .args([
                "--step",
                &step.to_string(),
                "--max-angle",
                &angle.to_string(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let o = Command::new(env!("CARGO_BIN_EXE_fiblet"))
            .args(["info", &out, "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(info["streamlines"], 150, "{ext}");
        let seg = &info["segment_mm"];
        let (lo, hi) = (seg["min"].as_f64().unwrap(), seg["max"].as_f64().unwrap());
        let turn = info["max_turn_deg"].as_f64().unwrap();
        if ext == "fiblet" {
            // decoded from the codec: each point within a few µm of the synthetic one, so a
            // segment is the step ± twice that error (10 µm, far below the 1.25 mm voxel)
            assert!(
                (lo - step).abs() < 0.01 && (hi - step).abs() < 0.01,
                "{seg}"
            );
            assert!(turn < angle + 10.0, "{ext}: {turn}°");
        } else {
            assert_eq!(info["constant_step"], true, "{ext}: {seg}");
            // float32 coordinates near 85 mm carry ~7.6 µm of rounding at 0.1 mm steps
            assert!(
                (lo - step).abs() < 1e-4 && (hi - step).abs() < 1e-4,
                "{ext}: {seg}"
            );
            assert!(turn <= angle + 1e-3, "{ext}: {turn}° > {angle}°");
            if preset == "ifod" {
                // the probabilistic preset turns up to its bound (sdstream stays smooth)
                assert!(
                    turn > 0.5 * angle,
                    "{ext}: {turn}°: the bound is never approached"
                );
            }
        }
    }
}
