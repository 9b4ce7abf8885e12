//! Codec throughput on `.tck` files (one thread unless `--threads`), plus a hash of every output
//! so that a faster build can be checked bit for bit against an older one:
//! `cargo run --release -p fiblet-codec --example throughput -- [--reps R] [--dec-reps D]
//! [--best-reps B] [--threads T] [--cpu] [--skip-best] [--only SETTING] [--seq-only] FILE.tck...`
//! (`dec` is `decode_sequential`, `reused` the same decode into buffers kept from one run to
//! the next, as a chunked reader does; `--dec-reps`: decode repetitions, default R; decodes are short, so more repetitions find a
//! quiet moment on a loaded machine; `--best-reps`: repetitions of the best-mode encodes,
//! default 1; `--threads`: rayon threads, default 1; `--cpu`: encodes in points per second of
//! CPU time, all threads, from /proc, instead of wall time, for a shared machine). A benchmark, not a
//! test: the numbers depend on the machine and its load.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use fiblet_codec::*;
use std::time::Instant;

/// Minimal MRtrix `.tck` reader (Float32LE only): points and offsets.
fn read_tck(path: &str) -> (Vec<[f32; 3]>, Vec<u64>) {
    let bytes = std::fs::read(path).expect("read");
    let end = bytes
        .windows(4)
        .position(|w| w == b"END\n")
        .expect("END line");
    let head = String::from_utf8_lossy(&bytes[..end]);
    let mut data = 0usize;
    for line in head.lines() {
        if let Some(v) = line.strip_prefix("file:") {
            data = v
                .trim()
                .trim_start_matches('.')
                .trim()
                .parse()
                .expect("offset");
        }
    }
    let mut pts = Vec::new();
    let mut offs = vec![0u64];
    for c in bytes[data..].chunks_exact(12) {
        let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap());
        let p = [f(0), f(4), f(8)];
        if p[0].is_infinite() {
            break;
        }
        if p[0].is_nan() {
            if *offs.last().unwrap() != pts.len() as u64 {
                offs.push(pts.len() as u64);
            }
            continue;
        }
        pts.push(p);
    }
    if *offs.last().unwrap() != pts.len() as u64 {
        offs.push(pts.len() as u64);
    }
    (pts, offs)
}

fn fnv(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= b as u64;
        *h = h.wrapping_mul(0x100000001b3);
    }
}

fn hash_encoded(e: &Encoded) -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    fnv(&mut h, &e.header.to_bytes());
    for f in &e.fibers {
        fnv(&mut h, &f.to_bytes());
    }
    for w in &e.blocks {
        fnv(&mut h, &w.to_le_bytes());
    }
    fnv(&mut h, &e.report.sum_error_um.to_le_bytes());
    fnv(&mut h, &e.report.max_error_um.to_le_bytes());
    fnv(&mut h, &e.report.clamped_codes.to_le_bytes());
    for c in &e.report.error_histogram {
        fnv(&mut h, &c.to_le_bytes());
    }
    h
}

fn hash_points32(p: &[[f32; 3]]) -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    for q in p {
        for v in q {
            fnv(&mut h, &v.to_bits().to_le_bytes());
        }
    }
    h
}

fn hash_points64(p: &[[f64; 3]]) -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    for q in p {
        for v in q {
            fnv(&mut h, &v.to_bits().to_le_bytes());
        }
    }
    h
}

/// CPU time of this process so far (all threads), ns, from /proc (Linux); None elsewhere. On a
/// shared machine the wall clock counts the time other processes hold the cores; this does not.
fn cpu_ns() -> Option<u64> {
    let mut total = 0u64;
    for t in std::fs::read_dir("/proc/self/task").ok()? {
        let s = std::fs::read_to_string(t.ok()?.path().join("schedstat")).ok()?;
        total += s.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total)
}

/// Best of `reps` runs: wall seconds and CPU seconds (the CPU time of the run with the best
/// CPU time; `--cpu` reports these).
fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> ((f64, f64), T) {
    let mut best = f64::INFINITY;
    let mut best_cpu = f64::INFINITY;
    let mut out = None;
    for _ in 0..reps.max(1) {
        let c = cpu_ns();
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        if let (Some(a), Some(b)) = (c, cpu_ns()) {
            best_cpu = best_cpu.min((b - a) as f64 * 1e-9);
        }
        out = Some(r);
    }
    ((best, best_cpu), out.unwrap())
}

fn main() {
    let mut reps = 3usize;
    let mut dec_reps: Option<usize> = None;
    let mut threads = 1usize;
    let mut skip_best = false;
    let mut only: Option<String> = None;
    let mut seq_only = false;
    let mut cpu = false;
    let mut best_reps = 1usize;
    let mut files = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--reps" => reps = args.next().unwrap().parse().unwrap(),
            "--dec-reps" => dec_reps = Some(args.next().unwrap().parse().unwrap()),
            "--threads" => threads = args.next().unwrap().parse().unwrap(),
            "--skip-best" => skip_best = true,
            "--only" => only = args.next(),
            "--seq-only" => seq_only = true,
            "--cpu" => cpu = true,
            "--best-reps" => best_reps = args.next().unwrap().parse().unwrap(),
            _ => files.push(a),
        }
    }
    std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    let dec_reps = dec_reps.unwrap_or(reps);
    let mut settings: Vec<(&str, EncodeParams)> = vec![("paper", EncodeParams::paper())];
    if !skip_best {
        settings.push(("best", EncodeParams::best()));
        settings.push((
            "best-beam1",
            EncodeParams {
                beam_width: 1,
                ..EncodeParams::best()
            },
        ));
        settings.push((
            "best-1cap-b1",
            EncodeParams {
                beam_width: 1,
                per_fiblet_caps: false,
                ..EncodeParams::best()
            },
        ));
        settings.push((
            "best-fast",
            EncodeParams {
                beam_width: 1,
                cap_search: 0,
                ..EncodeParams::best()
            },
        ));
        for (name, beam) in [("best-b2-cs0", 2), ("best-b4-cs0", 4)] {
            settings.push((
                name,
                EncodeParams {
                    beam_width: beam,
                    cap_search: 0,
                    ..EncodeParams::best()
                },
            ));
        }
    }
    if let Some(o) = &only {
        settings.retain(|s| s.0 == o);
    }
    for file in &files {
        let (pts, offs) = read_tck(file);
        let n = pts.len() as f64;
        let name = file.rsplit('/').next().unwrap_or(file);
        for (sname, p) in &settings {
            let p = EncodeParams {
                irregular: Irregular::Encode,
                ..p.clone()
            };
            let (te, enc) = time(if *sname == "paper" { reps } else { best_reps }, || {
                encode(&pts, &offs, &p).unwrap()
            });
            let (td, dec) = time(dec_reps, || {
                decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap()
            });
            // the same decode into buffers kept from one run to the next (a chunked reader)
            let (mut reused, mut reused_offsets) = (Vec::new(), Vec::new());
            let (tr, _) = time(dec_reps + 1, || {
                decode_sequential_into(
                    &enc.header,
                    &enc.blocks,
                    &enc.fibers,
                    0..enc.fibers.len(),
                    &mut reused,
                    &mut reused_offsets,
                )
                .unwrap()
            });
            assert!(reused == dec.0, "the reused buffer's decode differs");
            let pick = |t: (f64, f64)| if cpu { t.1 } else { t.0 };
            // the kernel updates a running thread's CPU time only at ticks (ms): too coarse for
            // a decode, which is timed by the wall clock (best of `--dec-reps`)
            let (te, td, tr) = (pick(te), td.0, tr.0);
            if seq_only {
                println!(
                    "{name:<26} {sname:<12} pts {:>8} B/pt {:.3} mean {:>6.2} max {:>6.2} µm enc {:>8.2} Mp/s dec {:>8.2} Mp/s reused {:>8.2} Mp/s | enc {:016x} seq {:016x}",
                    pts.len(),
                    enc.report.bytes_per_point(),
                    enc.report.mean_error_um(),
                    enc.report.max_error_um,
                    n / te / 1e6,
                    n / td / 1e6,
                    n / tr / 1e6,
                    hash_encoded(&enc),
                    hash_points32(&dec.0)
                );
                continue;
            }
            let (t32, d32) = time(1, || {
                decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, 32).unwrap()
            });
            let t32 = t32.0;
            let (_, d8) = time(1, || {
                decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, 8).unwrap()
            });
            let (_, d64) = time(1, || {
                decode_f64(&enc.header, &enc.blocks, &enc.fibers).unwrap()
            });
            println!(
                "{name:<26} {sname:<10} pts {:>8} enc {:>8.2} Mp/s dec {:>8.2} Mp/s reused {:>8.2} Mp/s pfx32 {:>7.2} Mp/s | enc {:016x} seq {:016x} p32 {:016x} p8 {:016x} f64 {:016x}",
                pts.len(),
                n / te / 1e6,
                n / td / 1e6,
                n / tr / 1e6,
                n / t32 / 1e6,
                hash_encoded(&enc),
                hash_points32(&dec.0),
                hash_points32(&d32.0),
                hash_points32(&d8.0),
                hash_points64(&d64.0),
            );
        }
    }
}
