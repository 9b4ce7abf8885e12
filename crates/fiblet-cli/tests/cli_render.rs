//! `fiblet render` and `fiblet bench render` on the test device (lavapipe in CI): the files
//! `render` promises, the pipelines agreeing on what they draw, and what `bench render
//! --wrong-pixels` reports for each culling scheme.
#![allow(clippy::unwrap_used)]

use std::path::Path;
mod common;

use common::{fiblet, scratch};
use std::process::Output;

/// Exit 3 means "no usable Vulkan device": the test is skipped, except under CI=true where it
/// fails (CI installs lavapipe).
fn gpu_ran(o: &Output) -> bool {
    let stderr = String::from_utf8_lossy(&o.stderr);
    if o.status.code() == Some(3) {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but no usable Vulkan device: {stderr}"
        );
        eprintln!("skipping: {stderr}");
        return false;
    }
    assert!(o.status.success(), "{stderr}");
    true
}

fn synth(dir: &Path, fibers: u32, ext: &str) -> String {
    let out = dir.join(format!("s.{ext}")).display().to_string();
    let n = fibers.to_string();
    let o = fiblet(&["synth", "-o", &out, "--fibers", &n, "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// `fiblet render INPUT` with one pipeline into `dir`: the PNG, camera and (with `ids`) id
/// paths it wrote, and the process output.
fn render(dir: &Path, input: &str, pipeline: &str, size: &str, ids: bool) -> (Output, [String; 3]) {
    let path = |ext: &str| dir.join(format!("{pipeline}.{ext}")).display().to_string();
    let (png, cam, id) = (path("png"), path("json"), path("u32"));
    let mut args = vec![
        "render",
        input,
        "-o",
        &png,
        "--size",
        size,
        "--pipeline",
        pipeline,
        "--camera",
        &cam,
    ];
    if ids {
        args.extend(["--ids", &id]);
    }
    let o = fiblet(&args);
    (o, [png.clone(), cam.clone(), id.clone()])
}

#[test]
fn render_writes_png_ids_and_camera_and_the_pipelines_agree() {
    let dir = scratch("cli-render");
    // a .tck: every pipeline frames the camera on the bounding box of its points
    let input = synth(&dir, 200, "tck");
    let (w, h) = (96usize, 64usize);
    let mut images = Vec::new();
    for pipeline in ["compute", "mesh", "lines"] {
        let (o, [png, cam, ids]) = render(&dir, &input, pipeline, "96x64", true);
        if !gpu_ran(&o) {
            return;
        }
        assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
        let bytes = std::fs::read(&ids).unwrap();
        assert_eq!(bytes.len(), w * h * 4, "{pipeline}: one u32 per pixel");
        let id: Vec<u32> = bytes
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        let covered = id.iter().filter(|&&v| v != 0).count();
        assert!(covered > w * h / 20, "{pipeline}: {covered} pixels drawn");
        assert!(
            id.iter().all(|&v| v <= 200),
            "{pipeline}: ids are fiber index + 1"
        );
        let camera: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&cam).unwrap()).unwrap();
        assert_eq!(
            (camera["width"].as_u64(), camera["height"].as_u64()),
            (Some(96), Some(64))
        );
        assert_eq!(camera["view"].as_array().unwrap().len(), 16);
        assert_eq!(camera["projection"].as_array().unwrap().len(), 16);
        images.push((pipeline, id));
    }
    // same camera, same fibers: the backends light the same pixels with the same fibers
    let (_, reference) = &images[0];
    for (pipeline, id) in &images[1..] {
        let either = reference
            .iter()
            .zip(id)
            .filter(|(a, b)| **a != 0 || **b != 0);
        let (n, same) = either.fold((0, 0), |(n, s), (a, b)| (n + 1, s + usize::from(a == b)));
        assert!(
            same * 100 >= n * 95,
            "{pipeline} agrees with compute on {same} of {n} pixels"
        );
    }
}

/// A `.fiblet` is framed on its anchors' box (known without decoding) by every pipeline,
/// `lines` included, which decodes the file: one file, one view.
#[test]
fn render_frames_a_fiblet_file_alike_in_every_pipeline() {
    let dir = scratch("cli-render-frame");
    let input = synth(&dir, 60, "fiblet");
    let mut cameras = Vec::new();
    for pipeline in ["lines", "compute", "mesh"] {
        let (o, [_, cam, _]) = render(&dir, &input, pipeline, "64x48", false);
        if !gpu_ran(&o) {
            return;
        }
        let camera: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&cam).unwrap()).unwrap();
        cameras.push((pipeline, camera));
    }
    for (pipeline, camera) in &cameras[1..] {
        assert_eq!(
            (&camera["view"], &camera["projection"]),
            (&cameras[0].1["view"], &cameras[0].1["projection"]),
            "{pipeline} and lines frame the file differently"
        );
    }
}

/// `fiblet bench render` on `fibers` synthetic fibers with `args`: its JSON report, or `None`
/// when there is no GPU (see [`gpu_ran`]).
fn bench_report(scratch_name: &str, fibers: u32, args: &[&str]) -> Option<serde_json::Value> {
    let dir = scratch(scratch_name);
    let input = synth(&dir, fibers, "fiblet");
    let json = dir.join("bench.json").display().to_string();
    let mut all = vec!["bench", "render", &input];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--json", &json]);
    if !gpu_ran(&fiblet(&all)) {
        return None;
    }
    Some(serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap())
}

#[test]
fn bench_render_reports_wrong_pixels_per_culling_scheme() {
    let Some(report) = bench_report(
        "cli-bench",
        800,
        &[
            "--size",
            "96x96",
            "--zoom",
            "2",
            "--frames",
            "3",
            "--pipeline",
            "compute,mesh",
            "--culling",
            "none,paper,two-pass",
            "--wrong-pixels",
        ],
    ) else {
        return;
    };
    let runs = report["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 6, "two pipelines × three schemes: {runs:?}");
    for run in runs {
        let what = format!("{} {}", run["pipeline"], run["culling"]);
        let frames = run["frames"].as_u64().unwrap();
        assert_eq!(frames, 3, "{what}");
        if run["culling"] == "none" {
            // a frame without culling is its own reference: not drawn twice
            assert!(run["wrong_pixels"].is_null(), "{what}");
            continue;
        }
        let wrong: Vec<u64> = run["wrong_pixels"]
            .as_array()
            .unwrap_or_else(|| panic!("{what}: no wrong_pixels"))
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(wrong.len() as u64, frames, "{what}");
        let decoded = run["fiblets_decoded_mean"].as_f64().unwrap();
        let tested = run["fiblets_tested_mean"].as_f64().unwrap();
        match run["culling"].as_str().unwrap() {
            // two-pass never drops a visible fiblet
            "two-pass" => assert!(wrong.iter().all(|&w| w == 0), "{what}: {wrong:?}"),
            // the paper's scheme may miss a few pixels while the camera turns
            _ => assert!(wrong.iter().all(|&w| w < 50), "{what}: {wrong:?}"),
        }
        assert!(
            decoded < tested,
            "{what}: nothing culled ({decoded} of {tested})"
        );
    }
}

#[test]
fn bench_render_takes_schemes_per_pipeline_and_a_frame_floor() {
    let Some(report) = bench_report(
        "cli-bench-plan",
        300,
        &[
            "--size",
            "64x64",
            "--frames",
            "5",
            "--pipeline",
            "mesh=none+two-pass,compute=none",
            "--culling",
            "paper",
            "--max-seconds",
            "0",
            "--min-frames",
            "2",
        ],
    ) else {
        return;
    };
    let runs: Vec<(String, String, u64, bool)> = report["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["pipeline"].as_str().unwrap().to_string(),
                r["culling"].as_str().unwrap().to_string(),
                r["frames"].as_u64().unwrap(),
                r["median_after_first_ms"].is_f64(),
            )
        })
        .collect();
    let want = |p: &str, c: &str| (p.to_string(), c.to_string(), 2, true);
    assert_eq!(
        runs,
        vec![
            want("mesh", "none"),
            want("mesh", "two-pass"),
            want("compute", "none")
        ],
        "each pipeline its own schemes, and 2 frames past a zero budget"
    );
}
