//! The `.fiblet` container: write → open → decode round trip, data arrays and header carried
//! through, and damaged files refused with an error naming the byte.

#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

use fiblet_codec::{encode, EncodeParams};
use fiblet_format::fiblet_file::{write_fiblet, FibletFile, FibletMeta};
use fiblet_format::{DataArray, FormatError};

fn helix(n_fibers: usize, n_points: usize) -> (Vec<[f32; 3]>, Vec<u64>) {
    let mut pts = Vec::new();
    let mut offsets = vec![0u64];
    for f in 0..n_fibers {
        // a helix of radius 5 mm and pitch chosen so each step is exactly 0.5 mm
        let (r, c) = (5.0f64, 1.0f64);
        let dt = 0.5 / (r * r + c * c).sqrt();
        for i in 0..n_points {
            let t = i as f64 * dt + f as f64;
            pts.push([
                (r * t.cos() + f as f64 * 3.0) as f32,
                (r * t.sin()) as f32,
                (c * t) as f32,
            ]);
        }
        offsets.push(pts.len() as u64);
    }
    (pts, offsets)
}

fn sample(dir: &std::path::Path) -> (std::path::PathBuf, fiblet_codec::Encoded, Vec<DataArray>) {
    let (pts, offsets) = helix(7, 150);
    let enc = encode(&pts, &offsets, &EncodeParams::default()).unwrap();
    let fa = DataArray {
        name: "fa".into(),
        columns: 1,
        data: (0..enc.header.point_count)
            .map(|i| i as f32 * 0.25)
            .collect(),
    };
    let path = dir.join("s.fiblet");
    let meta = FibletMeta {
        source_format: "tck".into(),
        header: vec![
            ("step_size".into(), "0.5".into()),
            ("roi".into(), "a".into()),
        ],
        ..Default::default()
    };
    write_fiblet(&path, &enc, meta, std::slice::from_ref(&fa), &[]).unwrap();
    (path, enc, vec![fa])
}

#[test]
fn round_trip_keeps_blocks_fibers_arrays_and_header() {
    let dir = tempfile::tempdir().unwrap();
    let (path, enc, arrays) = sample(dir.path());
    let f = FibletFile::open(&path).unwrap();
    assert_eq!(f.header, enc.header);
    assert_eq!(f.blocks(), enc.blocks);
    assert_eq!(f.fibers(), enc.fibers);
    assert_eq!(f.block_bytes().len(), enc.blocks.len() * 4);
    let t = f.to_tractogram().unwrap();
    let (want, want_off) =
        fiblet_codec::decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
    assert_eq!(t.points, want);
    assert_eq!(t.offsets, want_off);
    assert_eq!(t.point_data, arrays);
    assert_eq!(t.header_value("step_size"), Some("0.5"));
    assert!((f.report.max_error_um - enc.report.max_error_um).abs() < 1e-9);
}

#[test]
fn damaged_files_are_refused_with_a_location() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _, _) = sample(dir.path());
    let good = std::fs::read(&path).unwrap();
    let bad = dir.path().join("bad.fiblet");
    for cut in [0usize, 10, 47, 60, good.len() / 2, good.len() - 1] {
        std::fs::write(&bad, &good[..cut]).unwrap();
        let err = FibletFile::open(&bad)
            .err()
            .expect("truncated file accepted");
        assert!(err.is_bad_input(), "{err}");
        assert!(err.to_string().contains("bad.fiblet"), "{err}");
    }
    // one flipped bit in the block array
    let mut flipped = good.clone();
    flipped[100] ^= 0x10;
    std::fs::write(&bad, &flipped).unwrap();
    let err = FibletFile::open(&bad)
        .err()
        .expect("damaged blocks accepted");
    assert!(
        matches!(err, FormatError::Format { .. }) && err.to_string().contains("checksum"),
        "{err}"
    );
    let mut magic = good;
    magic[0] = b'X';
    std::fs::write(&bad, &magic).unwrap();
    assert!(FibletFile::open(&bad).is_err());
}

#[test]
fn an_unfinished_writer_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("never.fiblet");
    let w =
        fiblet_format::fiblet_file::FibletWriter::create(&path, FibletMeta::default(), &[], &[])
            .unwrap();
    drop(w);
    assert!(!path.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

/// Decoding chunk by chunk (`FibletChunks`, what `TractogramReader` streams) gives the whole
/// decode's points, offsets and both kinds of arrays, whatever the chunk size.
#[test]
fn chunked_reading_equals_the_whole_decode() {
    let dir = tempfile::tempdir().unwrap();
    let (pts, offsets) = helix(9, 130);
    let enc = encode(&pts, &offsets, &EncodeParams::default()).unwrap();
    let fa = DataArray {
        name: "fa".into(),
        columns: 1,
        data: (0..enc.header.point_count).map(|i| i as f32).collect(),
    };
    let weight = DataArray {
        name: "weight".into(),
        columns: 2,
        data: (0..2 * enc.header.fiber_count)
            .map(|i| 0.5 + i as f32)
            .collect(),
    };
    let path = dir.path().join("c.fiblet");
    let meta = FibletMeta {
        source_format: "tck".into(),
        header: vec![("step_size".into(), "0.5".into())],
        groups: vec![("odd".into(), vec![1, 3, 5])],
        ..Default::default()
    };
    write_fiblet(
        &path,
        &enc,
        meta,
        std::slice::from_ref(&fa),
        std::slice::from_ref(&weight),
    )
    .unwrap();
    let whole = FibletFile::open(&path).unwrap().to_tractogram().unwrap();
    for chunk_points in [1usize, 200, 500, 1 << 20] {
        let mut chunks = fiblet_format::fiblet_file::FibletChunks::new(
            FibletFile::open(&path).unwrap(),
            chunk_points,
        )
        .unwrap();
        let mut got = fiblet_format::Tractogram::new();
        got.point_data = vec![DataArray {
            data: vec![],
            ..fa.clone()
        }];
        got.streamline_data = vec![DataArray {
            data: vec![],
            ..weight.clone()
        }];
        let mut n_chunks = 0;
        while let Some(c) = chunks.next_chunk().unwrap() {
            n_chunks += 1;
            assert_eq!(c.header_value("step_size"), Some("0.5"));
            let base = got.points.len() as u64;
            got.points.extend_from_slice(&c.points);
            got.offsets.extend(c.offsets[1..].iter().map(|o| o + base));
            for (g, a) in got.point_data.iter_mut().zip(&c.point_data) {
                g.data.extend_from_slice(&a.data);
            }
            for (g, a) in got.streamline_data.iter_mut().zip(&c.streamline_data) {
                g.data.extend_from_slice(&a.data);
            }
        }
        assert_eq!(
            n_chunks,
            9usize.div_ceil(chunk_points.div_ceil(130)),
            "chunk of {chunk_points}"
        );
        assert_eq!(got.points, whole.points, "chunk of {chunk_points}");
        assert_eq!(got.offsets, whole.offsets);
        assert_eq!(got.point_data, whole.point_data);
        assert_eq!(got.streamline_data, whole.streamline_data);
        assert_eq!(got.streamline_data[0], weight);
    }
    let mut r = fiblet_format::TractogramReader::open(&path).unwrap();
    assert_eq!(r.meta().point_data, vec![("fa".to_string(), 1)]);
    assert_eq!(r.meta().streamline_data, vec![("weight".to_string(), 2)]);
    let c = r.next_chunk().unwrap().unwrap();
    assert_eq!(c.points, whole.points);
    assert!(r.next_chunk().unwrap().is_none());
    assert_eq!(r.groups(), &[("odd".to_string(), vec![1, 3, 5])]);
}

/// A `.fiblet.zst` path makes the writer compress the container with zstd at rest; `open`
/// reads it back to the same stream; a damaged archive is an error naming the file and byte.
#[test]
fn archives_round_trip_and_damage_is_an_error() {
    use fiblet_format::fiblet_file::{is_archive_path, write_fiblet_at_level, FibletWriter};
    let dir = tempfile::tempdir().unwrap();
    let (plain, enc, arrays) = sample(dir.path());
    let zst = dir.path().join("s.fiblet.zst");
    assert!(is_archive_path(&zst) && !is_archive_path(&plain));
    assert_eq!(
        fiblet_format::Format::from_path(&zst),
        Some(fiblet_format::Format::Fiblet)
    );
    assert_eq!(
        fiblet_format::Format::from_path(&dir.path().join("s.tck.zst")),
        None
    );
    let meta = FibletMeta {
        source_format: "tck".into(),
        ..Default::default()
    };
    write_fiblet_at_level(&zst, &enc, meta.clone(), &arrays, &[], Some(3)).unwrap();
    let packed = std::fs::read(&zst).unwrap();
    assert_eq!(&packed[..4], &[0x28, 0xB5, 0x2F, 0xFD], "not a zstd frame");
    let plain_len = std::fs::metadata(&plain).unwrap().len() as usize;
    assert!(packed.len() < plain_len, "{} >= {plain_len}", packed.len());
    let f = FibletFile::open(&zst).unwrap();
    assert_eq!(f.header, enc.header);
    assert_eq!(f.blocks(), enc.blocks);
    assert_eq!(f.fibers(), enc.fibers);
    let want = FibletFile::open(&plain).unwrap().to_tractogram().unwrap();
    assert_eq!(f.to_tractogram().unwrap().points, want.points);
    // the same from bytes in memory (`read_bytes`, fuzzing)
    let m = FibletFile::from_bytes(packed.clone(), &zst).unwrap();
    assert_eq!(m.blocks(), enc.blocks);
    assert!(FibletFile::from_bytes(packed[..packed.len() / 2].to_vec(), &zst).is_err());
    // no temporary file is left beside the output
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");

    // a level applies to archives only, and must be a zstd level
    let mut w = FibletWriter::create(&dir.path().join("p.fiblet"), meta.clone(), &[], &[]).unwrap();
    assert!(matches!(
        w.set_archive_level(3),
        Err(FormatError::Parameter { .. })
    ));
    let mut w = FibletWriter::create(&dir.path().join("q.fiblet.zst"), meta, &[], &[]).unwrap();
    assert!(matches!(
        w.set_archive_level(23),
        Err(FormatError::Parameter { .. })
    ));
    w.set_archive_level(22).unwrap();

    let bad = dir.path().join("bad.fiblet.zst");
    for cut in [4usize, 20, packed.len() / 2, packed.len() - 1] {
        std::fs::write(&bad, &packed[..cut]).unwrap();
        let err = FibletFile::open(&bad)
            .err()
            .expect("a truncated archive must be refused");
        let msg = err.to_string();
        assert!(
            msg.contains("bad.fiblet.zst") && msg.contains("byte"),
            "{msg}"
        );
    }
    let mut flipped = packed.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x5a;
    std::fs::write(&bad, &flipped).unwrap();
    assert!(
        FibletFile::open(&bad).is_err(),
        "a damaged archive must be refused"
    );
}

/// A zstd stream that unpacks to far more than any `.fiblet` would (here 300 MiB of zeros from
/// a few KB) is refused before it fills the temporary folder.
#[test]
fn an_archive_that_unpacks_to_absurd_sizes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let bomb = dir.path().join("bomb.fiblet.zst");
    let mut enc =
        zstd::stream::write::Encoder::new(std::fs::File::create(&bomb).unwrap(), 1).unwrap();
    let zeros = vec![0u8; 1 << 20];
    for _ in 0..300 {
        std::io::Write::write_all(&mut enc, &zeros).unwrap();
    }
    enc.finish().unwrap();
    let err = FibletFile::open(&bomb).err().expect("must be refused");
    assert!(err.to_string().contains("unpacks to more than"), "{err}");
}
