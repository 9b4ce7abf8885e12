//! Hostile and broken inputs: each gets a bad-input error naming the file and the place,
//! never a panic; tolerated oddities give warnings.

#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // tests may unwrap (docs/TEAM.md)

use fiblet_format::{read, read_with_warnings, FormatError};
use std::path::{Path, PathBuf};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data")
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn bad(p: &Path, needle: &str) -> FormatError {
    let e = read(p).expect_err(&format!("{} should be refused", p.display()));
    assert!(e.is_bad_input(), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains(p.file_name().unwrap().to_str().unwrap()),
        "names the file: {msg}"
    );
    assert!(msg.contains(needle), "expected `{needle}` in: {msg}");
    e
}

fn tck(header_extra: &str, body: &[f32]) -> Vec<u8> {
    let mut h = format!("mrtrix tracks\n{header_extra}datatype: Float32LE\nfile: . 100\nEND\n")
        .into_bytes();
    h.resize(100, 0);
    for v in body {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h
}

const N: f32 = f32::NAN;
const I: f32 = f32::INFINITY;

#[test]
fn tck_policies() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    // x-only NaN ends a streamline (MRtrix), Inf in x ends the file, data after it ignored.
    let p = put(
        d,
        "xnan.tck",
        &tck(
            "",
            &[
                1., 2., 3., N, 0., 0., 4., 5., 6., N, N, N, I, 0., 0., 9., 9., 9.,
            ],
        ),
    );
    let t = read(&p).unwrap();
    assert_eq!(t.offsets, vec![0, 1, 2]);
    // NaN in y only is a vertex.
    let p = put(d, "ynan.tck", &tck("", &[1., N, 3., N, N, N, I, I, I]));
    assert_eq!(read(&p).unwrap().n_points(), 1);
    // Missing Inf after a complete streamline: warning, not error.
    let p = put(d, "noinf.tck", &tck("", &[1., 2., 3., N, N, N]));
    let (t, w) = read_with_warnings(&p).unwrap();
    assert_eq!(t.n_streamlines(), 1);
    assert!(w.iter().any(|w| w.message.contains("Inf")));
    // A wrong (absurd) count is ignored.
    let p = put(
        d,
        "count.tck",
        &tck("count: 2147483648\n", &[1., 2., 3., N, N, N, I, I, I]),
    );
    assert_eq!(read(&p).unwrap().n_streamlines(), 1);
    // Empty streamline kept and reported.
    let p = put(
        d,
        "empty_sl.tck",
        &tck("", &[N, N, N, 1., 2., 3., N, N, N, I, I, I]),
    );
    let (t, w) = read_with_warnings(&p).unwrap();
    assert_eq!(t.offsets, vec![0, 0, 1]);
    assert!(w.iter().any(|w| w.message.contains("empty")));
    // CRLF, repeated keys and continuation lines.
    let mut b = b"mrtrix tracks\r\nroi: a\r\nroi: b\r\ncommand_history: x\r\n  more\r\ndatatype: Float32BE\r\nfile: . 120\r\nEND\r\n".to_vec();
    b.resize(120, 0);
    for v in [1f32, 2., 3., N, N, N, I, I, I] {
        b.extend_from_slice(&v.to_be_bytes());
    }
    let t = read(&put(d, "crlf.tck", &b)).unwrap();
    assert_eq!(t.points, vec![[1., 2., 3.]]);
    let roi: Vec<_> = t
        .header
        .iter()
        .filter(|k| k.0 == "roi")
        .map(|k| k.1.as_str())
        .collect();
    assert_eq!(roi, ["a", "b"]);
    assert_eq!(t.header_value("command_history"), Some("x\nmore"));
    // Float64.
    let mut b = b"mrtrix tracks\ndatatype: Float64LE\nfile: . 64\nEND\n".to_vec();
    b.resize(64, 0);
    for v in [
        1f64,
        2.,
        3.,
        f64::NAN,
        f64::NAN,
        f64::NAN,
        f64::INFINITY,
        0.,
        0.,
    ] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(
        read(&put(d, "f64.tck", &b)).unwrap().points,
        vec![[1., 2., 3.]]
    );
}

#[test]
fn tck_broken() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let good = tck("", &[1., 2., 3., 4., 5., 6., N, N, N, I, I, I]);
    bad(&put(d, "cut_header.tck", &good[..30]), "END");
    bad(&put(d, "mid_triplet.tck", &good[..100 + 12 + 5]), "triplet");
    bad(
        &put(d, "mid_streamline.tck", &good[..100 + 12]),
        "streamline 0",
    );
    let mut b = good.clone();
    let s = String::from_utf8_lossy(&b[..100]).replace("file: . 100", "file: . 999");
    b[..s.len()].copy_from_slice(s.as_bytes());
    bad(&put(d, "offset_past_end.tck", &b), "999");
    let s = String::from_utf8_lossy(&good).replace("Float32LE", "Int16LE_");
    let e = read(&put(d, "dtype.tck", s.as_bytes())).unwrap_err();
    assert!(matches!(e, FormatError::Unsupported { .. }), "{e}");
    bad(&put(d, "nomagic.tck", b"hello\nEND\n"), "mrtrix tracks");
}

fn trk_from(fixture: &str) -> Vec<u8> {
    std::fs::read(data_dir().join("nibabel").join(fixture)).unwrap()
}

#[test]
fn trk_broken() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let good = trk_from("complex.trk");
    bad(&put(d, "short.trk", &good[..500]), "header");
    bad(
        &put(d, "mid_record.trk", &good[..good.len() - 7]),
        "truncated",
    );
    let mut b = good.clone();
    b[1000..1004].copy_from_slice(&(-5i32).to_le_bytes());
    bad(&put(d, "negative.trk", &b), "negative point count");
    let mut b = good.clone();
    b[1000..1004].copy_from_slice(&(1i32 << 30).to_le_bytes());
    bad(&put(d, "huge_count.trk", &b), "streamline 0");
    let mut b = good.clone();
    b[988..992].copy_from_slice(&i32::MIN.to_le_bytes()); // 2^31 streamlines as int32
    bad(&put(d, "n_count.trk", &b), "n_count");
    let mut b = good.clone();
    b[36..38].copy_from_slice(&1000i16.to_le_bytes());
    let e = bad(&put(d, "scalars.trk", &b), "n_scalars");
    assert!(matches!(e, FormatError::Limits { .. }));
    let mut b = good.clone();
    b[996..1000].copy_from_slice(&999i32.to_le_bytes());
    bad(&put(d, "hdr_size.trk", &b), "hdr_size");
    let mut b = good;
    b[992..996].copy_from_slice(&7i32.to_le_bytes());
    assert!(matches!(
        read(&put(d, "version.trk", &b)).unwrap_err(),
        FormatError::Unsupported { .. }
    ));
}

#[test]
fn vtk_broken() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let head = "# vtk DataFile Version 5.1\nx\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 1 1 2 2 2\n";
    let ok =
        format!("{head}LINES 2 3\nOFFSETS vtktypeint64\n0 3\nCONNECTIVITY vtktypeint64\n0 1 2\n");
    assert_eq!(
        read(&put(d, "ok.vtk", ok.as_bytes())).unwrap().n_points(),
        3
    );
    bad(
        &put(
            d,
            "nonmono.vtk",
            format!(
                "{head}LINES 3 3\nOFFSETS vtktypeint64\n0 3 2\nCONNECTIVITY vtktypeint64\n0 1 2\n"
            )
            .as_bytes(),
        ),
        "decrease",
    );
    bad(
        &put(
            d,
            "huge.vtk",
            format!("{head}LINES 2147483648 3\nOFFSETS vtktypeint64\n0 3\n").as_bytes(),
        ),
        "2147483648",
    );
    bad(
        &put(
            d,
            "past_end.vtk",
            format!(
                "{head}LINES 2 3\nOFFSETS vtktypeint64\n0 3\nCONNECTIVITY vtktypeint64\n0 1 7\n"
            )
            .as_bytes(),
        ),
        "outside",
    );
    bad(
        &put(
            d,
            "legacy_past.vtk",
            format!("{head}LINES 1 5\n9 0 1 2 0\n").as_bytes(),
        ),
        "past",
    );
    let e = read(&put(
        d,
        "dtype.vtk",
        b"# vtk DataFile Version 4.2\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 quaternion\n0 0 0\n",
    ))
    .unwrap_err();
    assert!(matches!(e, FormatError::Unsupported { .. }), "{e}");
    bad(&put(d, "cut.vtk", &ok.as_bytes()[..70]), "truncated");
    let bin = std::fs::read(data_dir().join("peers/dipy_det_40.vtk")).unwrap();
    bad(&put(d, "cut_bin.vtk", &bin[..bin.len() / 2]), "truncated");
}

#[test]
fn trx_broken() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let good = std::fs::read(data_dir().join("peers/dipy_det_40.trx")).unwrap();
    bad(&put(d, "cut.trx", &good[..good.len() / 2]), "zip");
    // Offsets past the end: rewrite the directory form with a bad last offset.
    let t = read(&data_dir().join("peers/dipy_det_40.trx")).unwrap();
    let dir = d.join("x.trx");
    std::fs::create_dir(&dir).unwrap();
    let n = t.n_streamlines();
    std::fs::write(dir.join("header.json"), format!("{{\"DIMENSIONS\":[64,48,40],\"VOXEL_TO_RASMM\":[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],\"NB_VERTICES\":{},\"NB_STREAMLINES\":{n}}}", t.n_points())).unwrap();
    std::fs::write(
        dir.join("positions.3.float32"),
        t.points
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    let mut offs = t.offsets.clone();
    offs[1] = 1 << 40;
    std::fs::write(
        dir.join("offsets.uint64"),
        offs.iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    bad(&dir, "past the end");
    std::fs::write(
        dir.join("offsets.uint64"),
        t.offsets
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    assert_eq!(read(&dir).unwrap().points, t.points, "directory TRX reads");
    std::fs::write(dir.join("header.json"), b"{\"NB_STREAMLINES\": 2147483648}").unwrap();
    bad(&dir, "header.json");
}

#[test]
fn random_bytes_behind_valid_magic() {
    let d = tempfile::tempdir().unwrap();
    let mut s = 99u64;
    for i in 0..200 {
        let mut junk = Vec::new();
        for _ in 0..(64 + i * 37) {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            junk.push(s as u8);
        }
        for (ext, magic) in [
            ("tck", &b"mrtrix tracks\n"[..]),
            ("trk", &b"TRACK\0"[..]),
            (
                "vtk",
                &b"# vtk DataFile Version 4.2\nt\nBINARY\nDATASET POLYDATA\n"[..],
            ),
            ("trx", &b"PK\x03\x04"[..]),
        ] {
            let mut b = magic.to_vec();
            b.extend_from_slice(&junk);
            let p = put(d.path(), &format!("junk{i}.{ext}"), &b);
            let _ = read(&p); // must return, not panic
        }
    }
}

/// Seeded mutation of every fixture: truncations and byte flips must never panic.
#[test]
fn mutated_fixtures_never_panic() {
    let d = tempfile::tempdir().unwrap();
    let mut s = 7u64;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let mut files = Vec::new();
    for g in ["nibabel", "dipy", "peers"] {
        for e in std::fs::read_dir(data_dir().join(g)).unwrap() {
            let p = e.unwrap().path();
            if matches!(
                p.extension().and_then(|x| x.to_str()),
                Some("tck" | "trk" | "vtk" | "trx")
            ) {
                files.push(p);
            }
        }
    }
    files.sort();
    let mut outcomes = [0usize; 2];
    for f in &files {
        let orig = std::fs::read(f).unwrap();
        let ext = f.extension().unwrap().to_str().unwrap();
        let rounds = if orig.len() > 50_000 { 40 } else { 120 };
        for r in 0..rounds {
            let mut b = orig.clone();
            match r % 3 {
                0 => b.truncate((rnd() as usize) % (b.len() + 1)),
                1 => {
                    for _ in 0..1 + rnd() % 8 {
                        let i = (rnd() as usize) % b.len().max(1);
                        if !b.is_empty() {
                            b[i] ^= 1 << (rnd() % 8);
                        }
                    }
                }
                _ => {
                    // Flips concentrated in the header, where counts live.
                    let lim = b.len().clamp(1, 1100);
                    for _ in 0..1 + rnd() % 4 {
                        let i = (rnd() as usize) % lim;
                        if i < b.len() {
                            b[i] = rnd() as u8;
                        }
                    }
                }
            }
            let p = put(d.path(), &format!("m.{ext}"), &b);
            let from_file = read(&p).is_ok();
            let fmt = fiblet_format::Format::from_path(&p).unwrap();
            // The in-memory parsers agree with the file parsers on what is acceptable.
            let from_bytes = fiblet_format::read_bytes(b, fmt, &p).is_ok();
            assert_eq!(from_file, from_bytes, "{}", f.display());
            outcomes[from_file as usize] += 1;
        }
    }
    assert!(outcomes[0] > 0 && outcomes[1] > 0, "{outcomes:?}");
}

/// Found by the `tck` and `stats` fuzz targets: points after the last NaN and before the
/// Inf end marker used to stay in the tractogram with no offset closing them (Ok with the
/// last offset short of the point count, and more points than `fiblet info`'s scanner
/// counted). They are dropped, as MRtrix does; the scanner agrees.
#[test]
fn tck_points_between_last_nan_and_inf_are_dropped() {
    use fiblet_format::stats::{scan_bytes, ScanOptions};
    use fiblet_format::{read_bytes, Format};
    let d = tempfile::tempdir().unwrap();
    let body = [1., 2., 3., N, N, N, 4., 5., 6., 7., 8., 9., I, I, I];
    let bytes = tck("count: 2\n", &body);
    let p = put(d.path(), "open_at_inf.tck", &bytes);
    let t = read(&p).unwrap();
    t.check().unwrap();
    assert_eq!(t.offsets, vec![0, 1]);
    assert_eq!(t.points, vec![[1., 2., 3.]]);
    let (m, warnings) = read_bytes(bytes.clone(), Format::Tck, &p).unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.to_string().contains("2 points after the last NaN")),
        "{warnings:?}"
    );
    assert_eq!(m.offsets, t.offsets);
    assert_eq!(m.points, t.points);
    let opts = ScanOptions { chunk_bytes: 12 };
    let s = scan_bytes(bytes, Format::Tck, &p, &opts).unwrap().unwrap();
    assert_eq!((s.stats.streamlines, s.stats.points), (1, 1));
    // The fuzzer's minimised input: big-endian, no count, one open point before the Inf.
    let min = b"mrtrix tracks3\ndatatype:Float32BE\nEND\n\x00\x00\x00\x7f\xc0\x00\x00\x7f\xc0\x00\x00\x60\x7f\x80\x00\x00\x7f\x80\x00\x00\x7f\x80\x00\x00";
    let p = put(d.path(), "fuzz_min.tck", min);
    let t = read(&p).unwrap();
    t.check().unwrap();
    assert_eq!(t.n_points(), 0);
}
