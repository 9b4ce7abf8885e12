//! Any finite float32 positions (subnormals, -0.0, huge values) and any data values come
//! back bit-exact from the formats that store float32 as is: tck, vtk (binary and ASCII), trx.

#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

use fiblet_format::{read, write, DataArray, SpatialHeader, Tractogram, WriteOptions};
use proptest::prelude::*;

fn finite() -> impl Strategy<Value = f32> {
    any::<u32>()
        .prop_map(f32::from_bits)
        .prop_filter("finite", |v| v.is_finite())
}

fn tractogram() -> impl Strategy<Value = Tractogram> {
    prop::collection::vec(
        prop::collection::vec([finite(), finite(), finite()], 0..6),
        0..6,
    )
    .prop_flat_map(|sls| {
        let n_pts: usize = sls.iter().map(Vec::len).sum();
        let n_sl = sls.len();
        (
            Just(sls),
            prop::collection::vec(finite(), n_pts * 2),
            prop::collection::vec(finite(), n_sl),
        )
    })
    .prop_map(|(sls, pd, sd)| {
        let mut t = Tractogram::new();
        for s in &sls {
            t.push_streamline(s);
        }
        t.point_data = vec![DataArray {
            name: "two cols".into(),
            columns: 2,
            data: pd,
        }];
        t.streamline_data = vec![DataArray {
            name: "w".into(),
            columns: 1,
            data: sd,
        }];
        t
    })
}

fn bits(v: &[[f32; 3]]) -> Vec<u32> {
    v.iter().flatten().map(|x| x.to_bits()).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn float32_formats_are_bit_exact(t in tractogram()) {
        let dir = tempfile::tempdir().unwrap();
        let reference = SpatialHeader::from_affine(fiblet_format::space::IDENTITY, [10, 10, 10]);
        for (name, ascii, keeps_data) in [("a.tck", false, false), ("b.vtk", false, true), ("c.vtk", true, true), ("d.trx", false, true)] {
            let p = dir.path().join(name);
            let opts = WriteOptions { reference: Some(reference.clone()), vtk_ascii: ascii };
            write(&p, &t, &opts).unwrap();
            let r = read(&p).unwrap();
            prop_assert_eq!(&r.offsets, &t.offsets, "{}", name);
            prop_assert_eq!(bits(&r.points), bits(&t.points), "{}", name);
            if keeps_data {
                let a: Vec<u32> = r.point_data[0].data.iter().map(|x| x.to_bits()).collect();
                let b: Vec<u32> = t.point_data[0].data.iter().map(|x| x.to_bits()).collect();
                prop_assert_eq!(a, b, "{} point data", name);
                prop_assert_eq!(&r.point_data[0].name, "two cols");
                let a: Vec<u32> = r.streamline_data[0].data.iter().map(|x| x.to_bits()).collect();
                let b: Vec<u32> = t.streamline_data[0].data.iter().map(|x| x.to_bits()).collect();
                prop_assert_eq!(a, b, "{} streamline data", name);
            }
        }
    }
}

#[test]
fn tck_refuses_a_point_it_would_read_as_a_delimiter() {
    let mut t = Tractogram::new();
    t.push_streamline(&[[0.0, 1.0, 2.0], [f32::NAN, 0.0, 0.0]]);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.tck");
    let e = write(&p, &t, &WriteOptions::default()).unwrap_err();
    assert!(e.to_string().contains("streamline 0 point 1"), "{e}");
    assert!(!p.exists());
}
