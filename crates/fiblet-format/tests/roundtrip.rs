//! Every format -> every other format -> back: float32 positions bit-exact, data kept where
//! both formats hold it, and a warning naming whatever was dropped.

#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // tests may unwrap (docs/TEAM.md)

use fiblet_format::{
    read, read_with_warnings, write, DataArray, SpatialHeader, Tractogram, WriteOptions,
};
use std::path::Path;

/// Dyadic coordinates (multiples of 1/1024) survive trk's voxmm shift and scale exactly,
/// so positions must come back bit-exact through every format.
fn sample() -> Tractogram {
    let mut t = Tractogram::new();
    let mut s = 12345u64;
    let mut rnd = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let lens = [1usize, 2, 5, 17, 3, 40];
    let mut fa = Vec::new();
    let mut col = Vec::new();
    for &n in &lens {
        let pts: Vec<[f32; 3]> = (0..n)
            .map(|_| {
                let mut p = [0f32; 3];
                for v in p.iter_mut() {
                    *v = ((rnd() % 102_400) as f32 - 51_200.0) / 1024.0;
                }
                p
            })
            .collect();
        for _ in 0..n {
            fa.push((rnd() % 1000) as f32 / 1000.0);
            for _ in 0..3 {
                col.push((rnd() % 256) as f32);
            }
        }
        t.push_streamline(&pts);
    }
    let ns = lens.len();
    t.point_data = vec![
        DataArray {
            name: "fa".into(),
            columns: 1,
            data: fa,
        },
        DataArray {
            name: "colors".into(),
            columns: 3,
            data: col,
        },
    ];
    t.streamline_data = vec![
        DataArray {
            name: "length".into(),
            columns: 1,
            data: (0..ns).map(|i| i as f32 * 1.5).collect(),
        },
        DataArray {
            name: "mean_colors".into(),
            columns: 3,
            data: (0..3 * ns).map(|i| i as f32).collect(),
        },
    ];
    t.spatial = Some(SpatialHeader {
        vox_to_ras: [
            [2.0, 0.0, 0.0, -64.0],
            [0.0, 2.0, 0.0, -48.0],
            [0.0, 0.0, 2.0, -40.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        dimensions: [64, 48, 40],
        voxel_sizes: [2.0, 2.0, 2.0],
        voxel_order: "RAS".into(),
    });
    t.header = vec![
        ("step_size".into(), "0.5".into()),
        ("roi".into(), "seed a".into()),
        ("roi".into(), "mask b".into()),
    ];
    t.groups = vec![("left".into(), vec![0, 2, 4])];
    t
}

#[derive(Clone, Copy)]
struct Holds {
    data: bool,
    groups: bool,
    header: bool,
    spatial: bool,
}

const FORMATS: [(&str, Holds, bool); 5] = [
    (
        "tck",
        Holds {
            data: false,
            groups: false,
            header: true,
            spatial: false,
        },
        false,
    ),
    (
        "trk",
        Holds {
            data: true,
            groups: false,
            header: false,
            spatial: true,
        },
        false,
    ),
    (
        "vtk",
        Holds {
            data: true,
            groups: false,
            header: false,
            spatial: false,
        },
        false,
    ),
    (
        "vtk",
        Holds {
            data: true,
            groups: false,
            header: false,
            spatial: false,
        },
        true,
    ),
    (
        "trx",
        Holds {
            data: true,
            groups: true,
            header: false,
            spatial: true,
        },
        false,
    ),
];

fn opts(reference: &Tractogram, ascii: bool) -> WriteOptions {
    WriteOptions {
        reference: reference.spatial.clone(),
        vtk_ascii: ascii,
    }
}

fn bits(t: &Tractogram) -> Vec<[u32; 3]> {
    t.points
        .iter()
        .map(|p| [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()])
        .collect()
}

#[test]
fn every_format_to_every_other_and_back() {
    let orig = sample();
    let dir = tempfile::tempdir().unwrap();
    for (i, &(a, ha, aa)) in FORMATS.iter().enumerate() {
        for (j, &(b, hb, ab)) in FORMATS.iter().enumerate() {
            let pa = dir.path().join(format!("a{i}.{a}"));
            let pb = dir.path().join(format!("b{i}_{j}.{b}"));
            let pc = dir.path().join(format!("c{i}_{j}.{a}"));
            let wa = write(&pa, &orig, &opts(&orig, aa)).unwrap();
            let ta = read(&pa).unwrap();
            let wb = write(&pb, &ta, &opts(&orig, ab)).unwrap();
            let tb = read(&pb).unwrap();
            write(&pc, &tb, &opts(&orig, aa)).unwrap();
            let tc = read(&pc).unwrap();
            let what = format!(
                "{a}{} -> {b}{} -> {a}",
                if aa { "(ascii)" } else { "" },
                if ab { "(ascii)" } else { "" }
            );
            for t in [&ta, &tb, &tc] {
                assert_eq!(t.offsets, orig.offsets, "{what}: offsets");
                assert_eq!(bits(t), bits(&orig), "{what}: positions bit-exact");
            }
            let both = ha.data && hb.data;
            if both {
                assert_eq!(tc.point_data, orig.point_data, "{what}: point data");
                assert_eq!(
                    tc.streamline_data, orig.streamline_data,
                    "{what}: streamline data"
                );
            } else {
                assert!(tc.point_data.is_empty());
            }
            if ha.groups && hb.groups {
                assert_eq!(tc.groups, orig.groups, "{what}: groups");
            }
            if ha.header && hb.header {
                assert_eq!(
                    tc.header
                        .iter()
                        .filter(|k| k.0 != "count")
                        .cloned()
                        .collect::<Vec<_>>(),
                    orig.header
                );
            }
            if ha.spatial && hb.spatial {
                let (x, y) = (tc.spatial.as_ref().unwrap(), orig.spatial.as_ref().unwrap());
                assert_eq!(x.vox_to_ras, y.vox_to_ras, "{what}: affine");
                assert_eq!(x.dimensions, y.dimensions, "{what}: dims");
            }
            // What a target cannot hold is named in a warning.
            let _ = &wb;
            let all = wa
                .iter()
                .map(|x| x.message.clone())
                .collect::<Vec<_>>()
                .join("\n");
            if !ha.data {
                assert!(
                    all.contains("`fa`") && all.contains("`mean_colors`"),
                    "{a}: {all}"
                );
            }
            if !ha.groups {
                assert!(all.contains("`left`"), "{a} groups warning: {all}");
            }
            if !ha.header {
                assert!(all.contains("`step_size`"), "{a} header warning: {all}");
            }
            if !ha.spatial {
                assert!(all.contains("spatial header"), "{a} spatial warning: {all}");
            }
        }
    }
}

#[test]
fn trk_keeps_arbitrary_floats_to_a_micrometre() {
    // Non-dyadic coordinates go through voxmm float32 arithmetic, as in every trk writer.
    let mut t = sample();
    for p in t.points.iter_mut() {
        for v in p.iter_mut() {
            *v = *v * 0.7 + 0.123;
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.trk");
    write(&p, &t, &WriteOptions::default()).unwrap();
    let r = read(&p).unwrap();
    for (a, b) in r.points.iter().zip(&t.points) {
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-5, "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn tck_to_trk_needs_a_reference() {
    let mut t = sample();
    t.spatial = None;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.trk");
    let e = write(&p, &t, &WriteOptions::default()).unwrap_err();
    assert!(e.to_string().contains("--reference"), "{e}");
    assert!(!p.exists(), "no partial output");
    let e = write(&dir.path().join("x.trx"), &t, &WriteOptions::default()).unwrap_err();
    assert!(e.to_string().contains("--reference"), "{e}");
}

#[test]
fn nifti_reference_gives_the_image_grid() {
    let mask = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/peers/mask.nii.gz");
    let sp = fiblet_format::read_reference(&mask).unwrap();
    assert_eq!(sp.dimensions, [64, 48, 40]);
    assert_eq!(sp.voxel_sizes, [1.0, 1.0, 1.0]);
    assert_eq!(sp.voxel_order, "RAS");
    assert_eq!(sp.vox_to_ras[0][3], -32.0);
    assert_eq!(sp.vox_to_ras[1][3], -24.0);
    assert_eq!(sp.vox_to_ras[2][3], -20.0);
    // The DIPY-written trk of the same tracking carries the same grid.
    let trk = mask.with_file_name("dipy_det_40.trk");
    let from_trk = fiblet_format::read_reference(&trk).unwrap();
    assert_eq!(from_trk.vox_to_ras, sp.vox_to_ras);
    assert_eq!(from_trk.dimensions, sp.dimensions);
}

#[test]
fn streaming_conversion_matches_whole_file() {
    let orig = sample();
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("in.trk");
    write(&src, &orig, &WriteOptions::default()).unwrap();
    for ext in ["tck", "trk", "vtk", "trx"] {
        let out = dir.path().join(format!("out.{ext}"));
        let mut r = fiblet_format::TractogramReader::open(&src).unwrap();
        let mut w =
            fiblet_format::TractogramWriter::create(&out, r.meta(), &WriteOptions::default())
                .unwrap();
        while let Some(c) = r.next_chunk().unwrap() {
            w.write_chunk(&c).unwrap();
        }
        w.finish().unwrap();
        let (t, _) = read_with_warnings(&out).unwrap();
        assert_eq!(bits(&t), bits(&orig), "{ext}");
        assert_eq!(t.offsets, orig.offsets, "{ext}");
    }
}

#[test]
fn dropped_writer_leaves_no_output() {
    let orig = sample();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.tck");
    {
        let mut w = fiblet_format::TractogramWriter::create(
            &out,
            &fiblet_format::Meta::of(fiblet_format::Format::Tck, &orig),
            &WriteOptions::default(),
        )
        .unwrap();
        w.write_chunk(&orig).unwrap();
    }
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "temp file removed"
    );
}

/// A `.trk`'s `image_orientation_patient` survives trk → trk and trk → tck → trk (carried as a
/// header key), instead of being written as zeros.
#[test]
fn trk_keeps_image_orientation_patient() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/dipy/tracks300.trk");
    let field = |p: &Path| std::fs::read(p).unwrap()[956..980].to_vec();
    let want = field(&src);
    assert!(want.iter().any(|&b| b != 0), "fixture has no orientation");
    let dir = tempfile::tempdir().unwrap();
    let t = fiblet_format::read(&src).unwrap();
    let direct = dir.path().join("a.trk");
    fiblet_format::write(&direct, &t, &WriteOptions::default()).unwrap();
    assert_eq!(field(&direct), want, "trk → trk");
    let tck = dir.path().join("b.tck");
    fiblet_format::write(&tck, &t, &WriteOptions::default()).unwrap();
    let back = fiblet_format::read(&tck).unwrap();
    let again = dir.path().join("c.trk");
    let opts = WriteOptions {
        reference: t.spatial.clone(),
        ..WriteOptions::default()
    };
    fiblet_format::write(&again, &back, &opts).unwrap();
    assert_eq!(field(&again), want, "trk → tck → trk");
}

/// Unsigned-char COLOR_SCALARS (DIPY's colours) are written back as COLOR_SCALARS, binary and
/// ASCII, with the same values, instead of becoming a float FIELD array.
#[test]
fn vtk_keeps_color_scalars() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/peers/dipy_det_40.vtk");
    let t = read(&src).unwrap();
    let colours = |t: &Tractogram| {
        t.point_data
            .iter()
            .chain(&t.streamline_data)
            .map(|a| (a.name.clone(), a.columns, a.data.clone()))
            .collect::<Vec<_>>()
    };
    let want = colours(&t);
    assert!(!want.is_empty(), "fixture has no colour scalars");
    let dir = tempfile::tempdir().unwrap();
    for (ascii, from) in [(false, &t), (true, &t)] {
        let out = dir.path().join(format!("o{ascii}.vtk"));
        let opts = WriteOptions {
            vtk_ascii: ascii,
            ..WriteOptions::default()
        };
        write(&out, from, &opts).unwrap();
        let bytes = std::fs::read(&out).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(
            text.contains("COLOR_SCALARS"),
            "ascii {ascii}: no COLOR_SCALARS; header {:?}",
            from.header
        );
        let back = read(&out).unwrap();
        assert_eq!(colours(&back), want, "ascii {ascii}");
    }
}

/// TRX per-group data (`dpg/GROUP/NAME`) is read and written back, instead of being dropped
/// with a warning; a format without groups names what it drops.
#[test]
fn trx_keeps_per_group_data() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("g.trx");
    std::fs::create_dir_all(src.join("groups")).unwrap();
    std::fs::create_dir_all(src.join("dpg/left")).unwrap();
    let pts: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).collect();
    std::fs::write(
        src.join("header.json"),
        r#"{"DIMENSIONS": [10, 10, 10], "VOXEL_TO_RASMM": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
            "NB_VERTICES": 4, "NB_STREAMLINES": 2}"#,
    )
    .unwrap();
    let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    std::fs::write(src.join("positions.3.float32"), bytes(&pts)).unwrap();
    let offs: Vec<u8> = [0i64, 2].iter().flat_map(|o| o.to_le_bytes()).collect();
    std::fs::write(src.join("offsets.int64"), offs).unwrap();
    std::fs::write(src.join("groups/left.uint32"), 1u32.to_le_bytes()).unwrap();
    std::fs::write(src.join("dpg/left/mean_fa.float32"), bytes(&[0.25])).unwrap();
    std::fs::write(src.join("dpg/left/color.3.uint8"), [255u8, 0, 10]).unwrap();
    let (t, warnings) = read_with_warnings(&src).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    let mut got: Vec<(String, String, Vec<f32>)> = t
        .group_data
        .iter()
        .map(|(g, a)| (g.clone(), a.name.clone(), a.data.clone()))
        .collect();
    got.sort_by(|a, b| a.1.cmp(&b.1));
    assert_eq!(
        got,
        vec![
            ("left".into(), "color".into(), vec![255.0, 0.0, 10.0]),
            ("left".into(), "mean_fa".into(), vec![0.25]),
        ]
    );
    let out = dir.path().join("out.trx");
    write(&out, &t, &WriteOptions::default()).unwrap();
    let back = read(&out).unwrap();
    let mut again: Vec<(String, String, Vec<f32>)> = back
        .group_data
        .iter()
        .map(|(g, a)| (g.clone(), a.name.clone(), a.data.clone()))
        .collect();
    again.sort_by(|a, b| a.1.cmp(&b.1));
    assert_eq!(again, got);
    assert_eq!(back.groups, t.groups);
    let tck = dir.path().join("out.tck");
    let w = write(&tck, &t, &WriteOptions::default()).unwrap();
    assert!(
        w.iter().any(|w| w.to_string().contains("per-group data")),
        "{w:?}"
    );
}
