//! The safety of outputs, through the real binary: every output is created with the umask's
//! mode (0644 under umask 022), a failing command leaves none of its outputs, and a command
//! killed by SIGTERM or SIGINT mid-write leaves no file behind and says so in its status.
#![allow(clippy::unwrap_used)]

mod common;

use common::scratch;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(rel)
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `fiblet ARGS` under `umask 022`.
fn fiblet_umask(args: &[&str]) -> Output {
    let mut cmd = Command::new("sh");
    cmd.arg("-c")
        .arg("umask 022; exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_fiblet"))
        .args(args);
    cmd.output().unwrap()
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p).unwrap().permissions().mode() & 0o777
}

/// Every kind of output gets 0666 & !umask, the `.fiblet` and `.fiblet.zst` ones included
/// (they used to be 0600), and so does the encoder's report.
#[test]
fn outputs_are_0644_under_umask_022() {
    let d = scratch("modes");
    let p = |n: &str| d.join(n).display().to_string();
    for ext in ["tck", "trk", "vtk", "trx", "fiblet", "fiblet.zst"] {
        let out = p(&format!("s.{ext}"));
        let o = fiblet_umask(&["synth", "-o", &out, "--fibers", "20", "-q"]);
        assert!(o.status.success(), "{ext}: {}", text(&o));
        assert_eq!(mode(Path::new(&out)), 0o644, "synth .{ext}");
    }
    let src = data("peers/mrtrix_sdstream_40.tck");
    for ext in ["tck", "vtk", "fiblet", "fiblet.zst"] {
        let out = p(&format!("c.{ext}"));
        let o = fiblet_umask(&["convert", src.to_str().unwrap(), &out]);
        assert!(o.status.success(), "{ext}: {}", text(&o));
        assert_eq!(mode(Path::new(&out)), 0o644, "convert .{ext}");
    }
    let o = fiblet_umask(&[
        "convert",
        src.to_str().unwrap(),
        &p("r.fiblet"),
        "--report",
        &p("r.json"),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(mode(&d.join("r.json")), 0o644, "report");
    // repacked container, both ways
    let o = fiblet_umask(&["convert", &p("c.fiblet.zst"), &p("u.fiblet")]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(mode(&d.join("u.fiblet")), 0o644, "unpacked .fiblet");
    assert!(
        !names(&d).iter().any(|n| n.starts_with('.')),
        "{:?}",
        names(&d)
    );
}

/// A command that cannot write one of its outputs writes none of them, and says so before
/// doing the work: `--report` into a missing folder used to leave the `.fiblet` (exit 3),
/// `render --ids` into one the PNG.
#[test]
fn a_failing_command_leaves_none_of_its_outputs() {
    let d = scratch("all-or-nothing");
    let src = data("peers/mrtrix_sdstream_40.tck");
    let fib = d.join("out.fiblet");
    let bad = d.join("nodir/r.json");
    let o = fiblet_umask(&[
        "convert",
        src.to_str().unwrap(),
        fib.to_str().unwrap(),
        "--report",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("nodir"), "{}", text(&o));
    assert!(names(&d).is_empty(), "left {:?}", names(&d));

    // render checks every output before opening a device: no GPU needed to see this
    let png = d.join("x.png");
    let ids = d.join("nodir/ids.u32");
    let o = fiblet_umask(&[
        "render",
        src.to_str().unwrap(),
        "-o",
        png.to_str().unwrap(),
        "--ids",
        ids.to_str().unwrap(),
        "--size",
        "64x48",
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("nodir"), "{}", text(&o));
    assert!(names(&d).is_empty(), "left {:?}", names(&d));

    // an output that is a folder, and one that is the input
    std::fs::create_dir(d.join("sub")).unwrap();
    let o = fiblet_umask(&[
        "convert",
        src.to_str().unwrap(),
        d.join("sub").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let copy = d.join("in.tck");
    std::fs::copy(&src, &copy).unwrap();
    let o = fiblet_umask(&[
        "convert",
        copy.to_str().unwrap(),
        copy.to_str().unwrap(),
        "-f",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert_eq!(std::fs::read(&copy).unwrap(), std::fs::read(&src).unwrap());
}

/// Starts `fiblet synth` into `out` (large enough to take a while), waits until its temporary
/// file is on disk, sends `signal` and returns what it printed and its status.
fn kill_mid_write(dir: &Path, out: &Path, signal: &str) -> Output {
    let child = Command::new(env!("CARGO_BIN_EXE_fiblet"))
        .args([
            "synth",
            "-o",
            out.to_str().unwrap(),
            "--fibers",
            "3000000",
            "-q",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        let started = std::fs::read_dir(dir).unwrap().any(|e| {
            let e = e.unwrap();
            e.file_name().to_string_lossy().starts_with(".fiblet")
                && e.metadata().map(|m| m.len() > 0).unwrap_or(false)
        });
        if started {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no temporary file appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let k = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(k.success());
    child.wait_with_output().unwrap()
}

/// SIGTERM or SIGINT while an output is being written: the temporary file is removed, the
/// target never appears, and the status is 128 + the signal with a message saying so — for
/// every output format (only trx used to clean up).
#[test]
fn a_signal_mid_write_leaves_no_file_and_says_so() {
    for (ext, signal, code, name) in [
        ("tck", "-TERM", 143, "SIGTERM"),
        ("trk", "-TERM", 143, "SIGTERM"),
        ("vtk", "-INT", 130, "SIGINT"),
        ("fiblet", "-TERM", 143, "SIGTERM"),
        ("fiblet.zst", "-INT", 130, "SIGINT"),
    ] {
        let d = scratch(&format!("signal-{}", ext.replace('.', "-")));
        let out = d.join(format!("big.{ext}"));
        let o = kill_mid_write(&d, &out, signal);
        assert_eq!(
            o.status.code(),
            Some(code),
            "{ext}: status {:?} (signal {:?}): {}",
            o.status,
            o.status.signal(),
            text(&o)
        );
        assert!(
            text(&o).contains(name) && text(&o).contains("removed"),
            "{ext}: {}",
            text(&o)
        );
        assert!(names(&d).is_empty(), "{ext}: left {:?}", names(&d));
    }
}

/// `-o -` / `-` streams a .tck to standard output (the same bytes as the file), `-` as input
/// reads a .tck from standard input, and `-` where a format cannot be streamed is refused.
#[test]
fn dash_is_standard_output_and_input_for_tck() {
    use std::io::Write;
    let d = scratch("stdio");
    let src = data("peers/mrtrix_sdstream_40.tck");
    let file = d.join("x.tck");
    let o = fiblet_umask(&[
        "convert",
        src.to_str().unwrap(),
        file.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = fiblet_umask(&["convert", src.to_str().unwrap(), "-", "-q"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        o.stdout == std::fs::read(&file).unwrap(),
        "stdout differs from the file"
    );
    let o = fiblet_umask(&["synth", "-o", "-", "--fibers", "5", "-q"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(o.stdout.starts_with(b"mrtrix tracks\n"));

    let run_stdin = |args: &[&str], input: &[u8]| {
        let mut child = Command::new(env!("CARGO_BIN_EXE_fiblet"))
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        child.stdin.take().unwrap().write_all(input).unwrap();
        child.wait_with_output().unwrap()
    };
    let o = run_stdin(&["info", "-", "--json"], &std::fs::read(&src).unwrap());
    assert!(o.status.success(), "{}", text(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["file"], "standard input");
    let back = d.join("back.tck");
    let o = run_stdin(
        &["convert", "-", back.to_str().unwrap(), "-q"],
        &std::fs::read(&src).unwrap(),
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(std::fs::read(&back).unwrap() == std::fs::read(&file).unwrap());
    let o = run_stdin(&["info", "-"], b"not a tractogram");
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("standard input"), "{}", text(&o));
    assert!(!text(&o).contains(".fiblet-"), "{}", text(&o));
    let o = fiblet_umask(&[
        "convert",
        src.to_str().unwrap(),
        d.join("y.fiblet").to_str().unwrap(),
        "--report",
        "-",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("not supported"), "{}", text(&o));
    assert!(!d.join("y.fiblet").exists());
}
