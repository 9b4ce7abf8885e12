//! `fiblet pick` and `fiblet extract` through the real binary: a pick names the fiber the
//! render's id buffer holds at that pixel, extract writes exactly the fibers a filter computed
//! here keeps, point for point, and a cut render removes what the box holds.
#![allow(clippy::unwrap_used)]

use std::path::Path;
mod common;

use common::{fiblet, scratch};

fn data(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(rel)
        .display()
        .to_string()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn lengths(t: &fiblet_format::Tractogram) -> Vec<f32> {
    t.offsets
        .windows(2)
        .map(|w| {
            t.points[w[0] as usize..w[1] as usize]
                .windows(2)
                .map(|s| {
                    let d = [0, 1, 2].map(|k| s[1][k] - s[0][k]);
                    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
                })
                .sum()
        })
        .collect()
}

#[test]
fn extract_writes_exactly_the_fibers_a_length_filter_keeps() {
    let d = scratch("extract");
    let src = data("peers/mrtrix_sdstream_40.tck");
    let input = fiblet_format::read(Path::new(&src)).unwrap();
    let l = lengths(&input);
    let mut sorted = l.clone();
    sorted.sort_by(f32::total_cmp);
    let min = sorted[sorted.len() / 2];
    let out = d.join("long.tck").display().to_string();
    let o = fiblet(&[
        "extract",
        &src,
        &out,
        "-f",
        "--min-length",
        &format!("{min}"),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let got = fiblet_format::read(Path::new(&out)).unwrap();
    let mut want = Vec::new();
    for (f, w) in input.offsets.windows(2).enumerate() {
        if l[f] >= min {
            want.push(input.points[w[0] as usize..w[1] as usize].to_vec());
        }
    }
    assert!(!want.is_empty() && want.len() < l.len());
    assert_eq!(got.offsets.len() - 1, want.len());
    for (k, w) in got.offsets.windows(2).enumerate() {
        assert_eq!(
            &got.points[w[0] as usize..w[1] as usize],
            &want[k][..],
            "fiber {k}"
        );
    }
    // By ids, into another format.
    let out = d.join("two.vtk").display().to_string();
    let o = fiblet(&["extract", &src, &out, "-f", "--ids", "3,5"]);
    assert!(o.status.success(), "{}", text(&o));
    let got = fiblet_format::read(Path::new(&out)).unwrap();
    assert_eq!(got.offsets.len(), 3);
    let w = &input.offsets[5..7];
    assert_eq!(
        &got.points[got.offsets[1] as usize..],
        &input.points[w[0] as usize..w[1] as usize]
    );
    let o = fiblet(&["extract", &src, &out, "-f", "--ids", "4000"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
}

#[test]
fn pick_names_the_fiber_of_the_id_buffer() {
    if std::env::var("CI").is_err() && fiblet_gpu::testing::context().is_none() {
        return;
    }
    let d = scratch("pick");
    let src = data("peers/mrtrix_sdstream_40.tck");
    let ids_path = d.join("ids.u32");
    let png = d.join("r.png").display().to_string();
    let common_args = [
        "--size",
        "160x120",
        "--azimuth",
        "30",
        "--pipeline",
        "compute",
    ];
    let mut a = vec!["render", &src, "-o", &png, "-f"];
    a.extend(common_args);
    let ids_arg = ids_path.display().to_string();
    a.extend(["--ids", &ids_arg]);
    let o = fiblet(&a);
    assert!(o.status.success(), "{}", text(&o));
    let ids: Vec<u32> = std::fs::read(&ids_path)
        .unwrap()
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mut picked = 0;
    for i in (0..ids.len()).step_by(97) {
        if ids[i] == 0 {
            continue;
        }
        let at = format!("{},{}", i % 160, i / 160);
        let mut a = vec!["pick", &src, "--at", &at, "--json"];
        a.extend(common_args);
        let o = fiblet(&a);
        assert!(o.status.success(), "{}", text(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(
            v["fiber"].as_u64().unwrap() + 1,
            u64::from(ids[i]),
            "at {at}"
        );
        assert!(v["length_mm"].as_f64().unwrap() > 0.0);
        picked += 1;
        if picked == 4 {
            break;
        }
    }
    assert_eq!(picked, 4);
    // A box cut over the whole data leaves nothing to pick.
    let mut a = vec![
        "pick",
        &src,
        "--at",
        "80,60",
        "--json",
        "--cut-box",
        "-500,-500,-500,500,500,500",
    ];
    a.extend(common_args);
    let o = fiblet(&a);
    assert!(o.status.success(), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("null"));
}

#[test]
fn info_states_the_one_byte_error_of_per_point_colour_maps() {
    let src = data("nibabel/complex.trk");
    let t = fiblet_format::read(Path::new(&src)).unwrap();
    let fa = t.point_data.iter().find(|d| d.name == "fa").unwrap();
    let lo = fa.data.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = fa.data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let o = fiblet(&["info", &src, "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let arrays = v["point_data"].as_array().unwrap();
    let entry = arrays.iter().find(|a| a["name"] == "fa").unwrap();
    assert_eq!(entry["range"][0].as_f64().unwrap() as f32, lo);
    assert_eq!(entry["range"][1].as_f64().unwrap() as f32, hi);
    let err = entry["gpu_colour_map_error"].as_f64().unwrap();
    assert!((err - f64::from(hi - lo) / 508.0).abs() < 1e-6, "{err}");
    // Three-column arrays (colours) have no one-byte map.
    let colors = arrays.iter().find(|a| a["name"] == "colors").unwrap();
    assert!(colors.get("range").is_none());
}

#[test]
fn colour_by_distance_needs_a_zone_and_follows_it() {
    if std::env::var("CI").is_err() && fiblet_gpu::testing::context().is_none() {
        return;
    }
    let d = scratch("distance");
    let src = data("peers/mrtrix_sdstream_40.tck");
    let t = fiblet_format::read(Path::new(&src)).unwrap();
    let mut c = [0f64; 3];
    for p in &t.points {
        (0..3).for_each(|k| c[k] += f64::from(p[k]) / t.points.len() as f64);
    }
    // trimesh's unit sphere, 10 mm around the data's mean point.
    let sphere = std::fs::read_to_string(data("meshes/sphere.obj")).unwrap();
    let moved: String = sphere
        .lines()
        .map(|l| match l.strip_prefix("v ") {
            Some(v) => {
                let x: Vec<f64> = v.split_whitespace().map(|s| s.parse().unwrap()).collect();
                format!(
                    "v {} {} {}\n",
                    c[0] + 10.0 * x[0],
                    c[1] + 10.0 * x[1],
                    c[2] + 10.0 * x[2]
                )
            }
            None => format!("{l}\n"),
        })
        .collect();
    let mesh = d.join("sphere.obj");
    std::fs::write(&mesh, moved).unwrap();
    let mesh = mesh.display().to_string();
    // Every fiber passes within 1e6 mm: the criterion keeps all, the distance is to the point.
    let near = format!("{},{},{},1e6", c[0], c[1], c[2]);
    let png = |name: &str, by: &str, extra: &[&str]| {
        let out = d.join(name).display().to_string();
        let mut a = vec!["render", &src, "-o", &out, "-f", "--size", "160x120"];
        a.extend([
            "--pipeline",
            "compute",
            "--shading",
            "colormap",
            "--color-by",
            by,
        ]);
        a.extend(extra);
        let o = fiblet(&a);
        (o, out)
    };
    let (o, _) = png("none.png", "distance", &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let (o, mesh_png) = png("mesh.png", "distance", &["--distance-to", &mesh]);
    assert!(o.status.success(), "{}", text(&o));
    let (o, point_png) = png("point.png", "distance", &["--near", &near]);
    assert!(o.status.success(), "{}", text(&o));
    let (o, len_png) = png("length.png", "length", &[]);
    assert!(o.status.success(), "{}", text(&o));
    let bytes = |p: &str| std::fs::read(p).unwrap();
    assert_ne!(bytes(&mesh_png), bytes(&len_png));
    assert_ne!(bytes(&point_png), bytes(&len_png));
}
