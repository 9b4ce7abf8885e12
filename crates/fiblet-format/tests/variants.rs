//! Format variants the fixtures do not cover: trk v1 / n_count 0 / unrecorded affine,
//! VTK int32 offsets, METADATA and FIELD blocks, TRX float16 + uint32 + groups, deflated TRX.

#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

use fiblet_format::{read, read_with_warnings};
use std::io::Write;
use std::path::{Path, PathBuf};

fn nib(name: &str) -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data/nibabel")
            .join(name),
    )
    .unwrap()
}

fn put(dir: &Path, name: &str, b: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, b).unwrap();
    p
}

#[test]
fn trk_v1_ncount0_and_unrecorded_affine_read_like_nibabel() {
    let d = tempfile::tempdir().unwrap();
    let orig = read(&put(d.path(), "simple.trk", &nib("simple.trk"))).unwrap();
    // Version 1: bytes 440..948 are reserved, the affine is the identity (with a warning).
    let mut b = nib("simple.trk");
    b[992..996].copy_from_slice(&1i32.to_le_bytes());
    for x in &mut b[440..504] {
        *x = 0xAB;
    }
    let (t, w) = read_with_warnings(&put(d.path(), "v1.trk", &b)).unwrap();
    assert_eq!(t.points, orig.points);
    assert!(w.iter().any(|w| w.message.contains("identity")));
    // n_count = 0 means "count until EOF".
    let mut b = nib("simple.trk");
    b[988..992].copy_from_slice(&0i32.to_le_bytes());
    assert_eq!(
        read(&put(d.path(), "n0.trk", &b)).unwrap().offsets,
        orig.offsets
    );
    // vox_to_ras[3][3] == 0: not recorded, identity.
    let mut b = nib("standard.trk");
    b[500..504].copy_from_slice(&0f32.to_le_bytes());
    let (t, w) = read_with_warnings(&put(d.path(), "noaff.trk", &b)).unwrap();
    assert!(w
        .iter()
        .any(|w| w.message.contains("vox_to_ras[3][3] == 0")));
    assert_eq!(
        t.spatial.unwrap().vox_to_ras,
        fiblet_format::space::IDENTITY
    );
    // Big-endian twin reads the same as the little-endian file.
    let le = read(&put(d.path(), "c.trk", &nib("complex.trk"))).unwrap();
    let be = read(&put(d.path(), "cbe.trk", &nib("complex_big_endian.trk"))).unwrap();
    assert_eq!(le, be);
}

#[test]
fn vtk_int32_offsets_metadata_and_field_data() {
    let d = tempfile::tempdir().unwrap();
    let text = "# vtk DataFile Version 5.1\ntitle\nASCII\nDATASET POLYDATA\nFIELD FieldData 1\nsource 1 1 int\n7\n\
POINTS 5 float\n0 0 0 1 0 0 2 0 0 0 1 0 0 2 0\nMETADATA\nINFORMATION 0\n\n\
LINES 3 5\nOFFSETS vtktypeint32\n0 3 5\nCONNECTIVITY vtktypeint32\n0 1 2 3 4\n\
POINT_DATA 5\nSCALARS fa float 1\nLOOKUP_TABLE default\n0.1 0.2 0.3 0.4 0.5\n\
FIELD FieldData 1\nrgb 3 5 unsigned_char\n1 2 3 4 5 6 7 8 9 10 11 12 13 14 15\nMETADATA\nINFORMATION 0\n\n\
CELL_DATA 2\nVECTORS dir float\n1 0 0 0 1 0\n";
    let t = read(&put(d.path(), "x.vtk", text.as_bytes())).unwrap();
    assert_eq!(t.offsets, vec![0, 3, 5]);
    assert_eq!(t.point_data.len(), 2);
    assert_eq!(t.point_data[0].name, "fa");
    assert_eq!(t.point_data[1].name, "rgb");
    assert_eq!(t.point_data[1].columns, 3);
    assert_eq!(t.point_data[1].data[14], 15.0);
    assert_eq!(t.streamline_data[0].name, "dir");
    assert_eq!(
        t.streamline_data[0].data,
        vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    );
    // Legacy layout with connectivity out of order: points follow the connectivity.
    let text = "# vtk DataFile Version 4.2\nt\nASCII\nDATASET POLYDATA\nPOINTS 3 double\n0 0 0 1 1 1 2 2 2\nLINES 1 4\n3 2 0 1\n";
    let t = read(&put(d.path(), "y.vtk", text.as_bytes())).unwrap();
    assert_eq!(t.points, vec![[2.0; 3], [0.0; 3], [1.0; 3]]);
}

fn le_bytes<T: Copy, const N: usize>(v: &[T], f: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| f(x)).collect()
}

#[test]
fn trx_float16_uint32_groups_directory_and_deflated_zip() {
    let d = tempfile::tempdir().unwrap();
    let pts: [f32; 9] = [0.5, 1.0, -2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
    let members: Vec<(&str, Vec<u8>)> = vec![
        (
            "header.json",
            br#"{"DIMENSIONS":[10,10,10],"VOXEL_TO_RASMM":[[2,0,0,-10],[0,2,0,-10],[0,0,2,-10],[0,0,0,1]],"NB_VERTICES":3,"NB_STREAMLINES":2}"#.to_vec(),
        ),
        ("positions.3.float16", le_bytes(&pts, |v| half::f16::from_f32(v).to_bits().to_le_bytes())),
        ("offsets.uint32", le_bytes(&[0u32, 1], u32::to_le_bytes)),
        ("dpv/fa.float64", le_bytes(&[0.25f64, 0.5, 0.75], f64::to_le_bytes)),
        ("dps/count.2.int16", le_bytes(&[1i16, 2, 3, 4], i16::to_le_bytes)),
        ("groups/left.uint32", le_bytes(&[1u32], u32::to_le_bytes)),
    ];
    let dir = d.path().join("x.trx");
    std::fs::create_dir_all(dir.join("dpv")).unwrap();
    std::fs::create_dir_all(dir.join("dps")).unwrap();
    std::fs::create_dir_all(dir.join("groups")).unwrap();
    for (n, b) in &members {
        std::fs::write(dir.join(n), b).unwrap();
    }
    let t = read(&dir).unwrap();
    let check = |t: &fiblet_format::Tractogram| {
        assert_eq!(t.offsets, vec![0, 1, 3]);
        assert_eq!(t.points[0], [0.5, 1.0, -2.0]);
        assert_eq!(t.points[2], [6.0, 7.0, 8.0]);
        assert_eq!(t.groups, vec![("left".to_string(), vec![1])]);
        let fa = t.point_data.iter().find(|a| a.name == "fa").unwrap();
        assert_eq!(fa.data, vec![0.25, 0.5, 0.75]);
        let c = t
            .streamline_data
            .iter()
            .find(|a| a.name == "count")
            .unwrap();
        assert_eq!((c.columns, c.data.clone()), (2, vec![1.0, 2.0, 3.0, 4.0]));
        let sp = t.spatial.as_ref().unwrap();
        assert_eq!(sp.voxel_sizes, [2.0; 3]);
        assert_eq!(sp.voxel_order, "RAS");
    };
    check(&t);
    let zp = d.path().join("z.trx");
    let mut z = zip::ZipWriter::new(std::fs::File::create(&zp).unwrap());
    for (n, b) in &members {
        let o = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        z.start_file(*n, o).unwrap();
        z.write_all(b).unwrap();
    }
    z.finish().unwrap();
    check(&read(&zp).unwrap());
}
