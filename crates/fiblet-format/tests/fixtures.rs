//! Every committed fixture (written by nibabel, DIPY, MRtrix3, VTK, trx-python) read by us
//! equals what the reference reader loaded, dumped in `tests/data/*/expected/`.

#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // tests may unwrap (docs/TEAM.md)

use std::path::{Path, PathBuf};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data")
}

fn f32s(path: &Path) -> Vec<f32> {
    let b = std::fs::read(path).unwrap();
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs().max(a.abs()) * 1e-3) || (a.is_nan() && b.is_nan())
}

/// Checks all fixtures with extension `ext`; returns how many were compared.
fn check_ext(ext: &str) -> usize {
    let mut n = 0;
    for group in ["nibabel", "dipy", "peers"] {
        let dir = data_dir().join(group);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().and_then(|e| e.to_str()) == Some(ext))
            .collect();
        files.sort();
        for f in files {
            let name = f.file_name().unwrap().to_str().unwrap().to_string();
            let jp = dir.join("expected").join(format!("{name}.json"));
            let meta: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&jp).unwrap()).unwrap();
            let got = fiblet_format::read(&f);
            if let Some(e) = meta.get("error") {
                let err =
                    got.expect_err(&format!("{name}: reference refused it ({e}), we read it"));
                assert!(err.is_bad_input(), "{name}: {err}");
                assert!(
                    err.to_string().contains(&name),
                    "message names the file: {err}"
                );
                n += 1;
                continue;
            }
            let t = got.unwrap_or_else(|e| panic!("{name}: {e}"));
            t.check().unwrap();
            let offsets: Vec<u64> = meta["offsets"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect();
            assert_eq!(t.offsets, offsets, "{name}: offsets");
            let vals = f32s(&dir.join("expected").join(format!("{name}.f32")));
            let np = t.points.len();
            let mut k = 0;
            for (i, p) in t.points.iter().enumerate() {
                for c in 0..3 {
                    assert!(
                        close(p[c], vals[k], 1e-4),
                        "{name}: point {i} axis {c}: ours {} reference {}",
                        p[c],
                        vals[k]
                    );
                    k += 1;
                }
            }
            for (kind, arrays, rows) in [
                ("point_data", &t.point_data, np),
                ("streamline_data", &t.streamline_data, t.n_streamlines()),
            ] {
                let want = meta[kind].as_array().unwrap();
                assert_eq!(arrays.len(), want.len(), "{name}: number of {kind} arrays");
                for (a, w) in arrays.iter().zip(want) {
                    assert_eq!(a.name, w["name"].as_str().unwrap(), "{name}: {kind} name");
                    let cols = w["columns"].as_u64().unwrap() as usize;
                    assert_eq!(a.columns, cols, "{name}: {kind} `{}` columns", a.name);
                    for (j, v) in a.data.iter().enumerate() {
                        assert!(
                            close(*v, vals[k], 1e-4),
                            "{name}: {kind} `{}` value {j}: ours {v} reference {}",
                            a.name,
                            vals[k]
                        );
                        k += 1;
                    }
                    assert_eq!(a.data.len(), rows * cols);
                }
            }
            assert_eq!(k, vals.len(), "{name}: all reference values compared");
            n += 1;
        }
    }
    n
}

#[test]
fn tck_fixtures_match_nibabel() {
    assert!(check_ext("tck") >= 13);
}

#[test]
fn trk_fixtures_match_nibabel() {
    assert!(check_ext("trk") >= 9);
}

#[test]
fn vtk_fixtures_match_vtk() {
    assert!(check_ext("vtk") >= 4);
}

#[test]
fn trx_fixtures_match_trx_python() {
    assert!(check_ext("trx") >= 1);
}
