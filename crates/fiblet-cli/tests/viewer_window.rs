//! The desktop viewer's real window under Xvfb, on lavapipe: started with `fiblet view`,
//! driven with xdotool (rotate, a standard view, a click that picks, a resize), and seen
//! through `xwd`, the X server's own screen grab, so that what is checked is what a person
//! sees. The picture is checked against a CPU projection of the file with the camera the
//! viewer saved: where fibers are, their orientation colours, and the fiber a click picks.
//!
//! Without Xvfb, xdotool or xwd the tests are skipped, except under CI=true where they fail
//! (`.ci/install-system.sh` installs them).
#![allow(clippy::unwrap_used)]

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

use common::{fiblet, scratch};
use glam::{Mat4, Vec3};

fn have(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// An X server of this test on a display of its own; killed on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn xvfb(offset: u32) -> Option<Xvfb> {
    let missing: Vec<&str> = ["Xvfb", "xdotool", "xwd"]
        .into_iter()
        .filter(|t| !have(t))
        .collect();
    if !missing.is_empty() {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but {missing:?} missing (.ci/install-system.sh installs them)"
        );
        eprintln!("skipping: {missing:?} not installed");
        return None;
    }
    for n in 0..50 {
        let num = 300 + (std::process::id() % 300) * 2 + offset + n * 600;
        if Path::new(&format!("/tmp/.X11-unix/X{num}")).exists() {
            continue;
        }
        let display = format!(":{num}");
        let child = Command::new("Xvfb")
            .args([&display, "-screen", "0", "1280x900x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let x = Xvfb { child, display };
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) {
            if Path::new(&format!("/tmp/.X11-unix/X{num}")).exists() {
                return Some(x);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    panic!("Xvfb did not start");
}

/// An RGB screen grab.
struct Grab {
    width: usize,
    height: usize,
    rgb: Vec<[u8; 3]>,
}

/// `xwd` of the window named `fiblet` (TrueColor, 32 bits a pixel, any byte order).
fn grab(display: &str) -> Grab {
    let o = Command::new("xwd")
        .args(["-silent", "-name", "fiblet", "-display", display])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "xwd: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let d = o.stdout;
    let word = |i: usize| u32::from_be_bytes([d[4 * i], d[4 * i + 1], d[4 * i + 2], d[4 * i + 3]]);
    let header = word(0) as usize;
    let (width, height) = (word(4) as usize, word(5) as usize);
    let byte_order = word(7);
    let bits_per_pixel = word(11);
    let bytes_per_line = word(12) as usize;
    let (rmask, gmask, bmask) = (word(14), word(15), word(16));
    let colours = word(19) as usize;
    assert_eq!(bits_per_pixel, 32, "xwd: expected 32 bits a pixel");
    let start = header + colours * 12;
    let shift = |m: u32| m.trailing_zeros();
    let mut rgb = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let i = start + y * bytes_per_line + x * 4;
            let b = [d[i], d[i + 1], d[i + 2], d[i + 3]];
            let v = if byte_order == 0 {
                u32::from_le_bytes(b)
            } else {
                u32::from_be_bytes(b)
            };
            rgb.push([
                ((v & rmask) >> shift(rmask)) as u8,
                ((v & gmask) >> shift(gmask)) as u8,
                ((v & bmask) >> shift(bmask)) as u8,
            ]);
        }
    }
    Grab { width, height, rgb }
}

fn drawn(c: [u8; 3]) -> bool {
    u32::from(c[0]) + u32::from(c[1]) + u32::from(c[2]) > 40
}

/// Pixels of the picture not covered by the overlay (top right) or the status line (bottom).
fn in_picture(x: usize, y: usize, w: usize, h: usize) -> bool {
    y + 48 < h && !(x + 300 > w && y < 150)
}

fn xdotool(display: &str, args: &[&str]) {
    let o = Command::new("xdotool")
        .args(args)
        .env("DISPLAY", display)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "xdotool {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn window_id(display: &str) -> String {
    let o = Command::new("xdotool")
        .args(["search", "--name", "^fiblet$"])
        .env("DISPLAY", display)
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .next()
        .expect("no window named fiblet")
        .to_string()
}

fn camera(path: &Path) -> (Mat4, usize, usize) {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let m = |k: &str| {
        let a: Vec<f32> = v[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        Mat4::from_cols_slice(&a)
    };
    (
        m("projection") * m("view"),
        v["width"].as_u64().unwrap() as usize,
        v["height"].as_u64().unwrap() as usize,
    )
}

/// A viewer process with its standard output read line by line.
struct Viewer {
    child: Child,
    lines: Receiver<String>,
}

impl Drop for Viewer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_viewer(display: &str, args: &[&str]) -> Viewer {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fiblet"))
        .args(args)
        .env("DISPLAY", display)
        .env_remove("WAYLAND_DISPLAY")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    Viewer { child, lines: rx }
}

fn wait_for(path: &Path, viewer: &mut Viewer) {
    let start = Instant::now();
    while !path.exists() {
        if let Some(status) = viewer.child.try_wait().unwrap() {
            panic!("the viewer exited ({status}) before drawing");
        }
        assert!(start.elapsed() < Duration::from_secs(240), "no first frame");
        std::thread::sleep(Duration::from_millis(200));
    }
    // the frame after the scripted one has been presented too
    std::thread::sleep(Duration::from_millis(800));
}

fn fraction_changed(a: &Grab, b: &Grab) -> f64 {
    let n = a.rgb.iter().zip(&b.rgb).filter(|(p, q)| p != q).count();
    n as f64 / a.rgb.len() as f64
}

fn picture_fraction(g: &Grab) -> f64 {
    let mut n = 0;
    let mut m = 0;
    for y in 0..g.height {
        for x in 0..g.width {
            if in_picture(x, y, g.width, g.height) {
                m += 1;
                n += usize::from(drawn(g.rgb[y * g.width + x]));
            }
        }
    }
    n as f64 / m as f64
}

fn synth(dir: &Path) -> PathBuf {
    let path = dir.join("s.tck");
    let o = fiblet(&[
        "synth",
        "-o",
        path.to_str().unwrap(),
        "--fibers",
        "400",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    path
}

/// Where the window shows fibers against where the CPU projection puts them: each within a
/// pixel of the other, both ways, over the picture (not the overlay or status line).
fn coverage_matches(g: &Grab, ids: &[u32], w: usize, h: usize) {
    let near_cpu = |x: usize, y: usize| {
        (y.saturating_sub(1)..(y + 2).min(h))
            .any(|yy| (x.saturating_sub(1)..(x + 2).min(w)).any(|xx| ids[yy * w + xx] != 0))
    };
    let near_screen = |x: usize, y: usize| {
        (y.saturating_sub(1)..(y + 2).min(h))
            .any(|yy| (x.saturating_sub(1)..(x + 2).min(w)).any(|xx| drawn(g.rgb[yy * w + xx])))
    };
    let (mut screen, mut screen_ok, mut cpu, mut cpu_ok) = (0, 0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            if !in_picture(x, y, w, h) {
                continue;
            }
            if drawn(g.rgb[y * w + x]) {
                screen += 1;
                screen_ok += usize::from(near_cpu(x, y));
            }
            if ids[y * w + x] != 0 {
                cpu += 1;
                cpu_ok += usize::from(near_screen(x, y));
            }
        }
    }
    let fraction = picture_fraction(g);
    assert!(
        fraction > 0.02,
        "only {:.3} of the window shows fibers",
        fraction
    );
    assert!(
        screen_ok as f64 > 0.95 * screen as f64,
        "{screen_ok} of {screen} drawn pixels lie on the CPU projection"
    );
    assert!(
        cpu_ok as f64 > 0.95 * cpu as f64,
        "{cpu_ok} of {cpu} projected pixels are drawn on the screen"
    );
}

#[test]
fn the_window_shows_the_tractogram_and_answers_the_mouse() {
    let Some(server) = xvfb(0) else { return };
    let dir = scratch("viewer-window");
    let tck = synth(&dir);
    let cam = dir.join("cam.json");
    let mut viewer = start_viewer(
        &server.display,
        &[
            "view",
            tck.to_str().unwrap(),
            "--size",
            "640x480",
            "--azimuth",
            "30",
            "--elevation",
            "15",
            "--panel",
            "off",
            "--save-camera",
            cam.to_str().unwrap(),
        ],
    );
    wait_for(&cam, &mut viewer);
    let g = grab(&server.display);
    assert_eq!((g.width, g.height), (640, 480));

    // the CPU projection of the file with the camera the window drew with
    let t = fiblet_format::read(&tck).unwrap();
    let (vp, w, h) = camera(&cam);
    assert_eq!((w, h), (640, 480));
    let ids = fiblet_gpu::cpu_raster::rasterize_polylines(&t.points, &t.offsets, vp, 640, 480);
    coverage_matches(&g, &ids, w, h);

    // orientation colours: the strongest channel is the axis the fiber runs along there
    let project = |p: [f32; 3]| {
        let q = vp * Vec3::from(p).extend(1.0);
        (
            (q.x / q.w + 1.0) * 0.5 * w as f32,
            (q.y / q.w + 1.0) * 0.5 * h as f32,
        )
    };
    let (mut coloured, mut agree) = (0, 0);
    let mut confusion = [[0usize; 3]; 3];
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(2) {
            let id = ids[y * w + x];
            if id == 0 || !in_picture(x, y, w, h) || !drawn(g.rgb[y * w + x]) {
                continue;
            }
            let f = (id - 1) as usize;
            let (a, b) = (t.offsets[f] as usize, t.offsets[f + 1] as usize);
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let mut best = (f32::INFINITY, Vec3::X);
            for i in a..b - 1 {
                let (p, q) = (project(t.points[i]), project(t.points[i + 1]));
                let d = ((p.0 + q.0) * 0.5 - px).powi(2) + ((p.1 + q.1) * 0.5 - py).powi(2);
                if d < best.0 {
                    best = (d, Vec3::from(t.points[i + 1]) - Vec3::from(t.points[i]));
                }
            }
            let dir = best.1.abs();
            let axis = if dir.x >= dir.y && dir.x >= dir.z {
                0
            } else if dir.y >= dir.z {
                1
            } else {
                2
            };
            let c = g.rgb[y * w + x];
            let channel = (0..3).max_by_key(|&k| c[k]).unwrap();
            coloured += 1;
            agree += usize::from(channel == axis);
            confusion[axis][channel] += 1;
        }
    }
    assert!(coloured > 200, "{coloured} pixels compared");
    assert!(
        agree as f64 > 0.8 * coloured as f64,
        "{agree} of {coloured} pixels have the orientation colour of the fiber there \
         (rows: axis x, y, z; columns: strongest channel R, G, B: {confusion:?})"
    );

    // a click on a drawn pixel where the projection shows one fiber alone (no other fiber
    // within 2 pixels) picks that fiber
    let display = server.display.clone();
    let wid = window_id(&display);
    let mut clicks = 0;
    'search: for y in (60..h - 60).step_by(3) {
        for x in (40..w - 320).step_by(5) {
            let id = ids[y * w + x];
            let alone = (y - 2..=y + 2).all(|yy| {
                (x - 2..=x + 2).all(|xx| ids[yy * w + xx] == id || ids[yy * w + xx] == 0)
            });
            if id == 0 || !alone || !drawn(g.rgb[y * w + x]) {
                continue;
            }
            let (xs, ys) = (x.to_string(), y.to_string());
            xdotool(&display, &["mousemove", "--window", &wid, &xs, &ys]);
            xdotool(&display, &["click", "1"]);
            let line = viewer
                .lines
                .recv_timeout(Duration::from_secs(60))
                .expect("no pick printed");
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            assert_eq!(
                v["fiber"].as_u64(),
                Some(u64::from(id - 1)),
                "a click at {x},{y} picked {line}, the CPU projection shows fiber {}",
                id - 1
            );
            clicks += 1;
            if clicks == 3 {
                break 'search;
            }
        }
    }
    assert_eq!(clicks, 3, "no pixel of a lone fiber to click");

    // a drag turns the view, a key brings the superior view
    let before = grab(&display);
    xdotool(&display, &["mousemove", "--window", &wid, "200", "240"]);
    xdotool(&display, &["mousedown", "1"]);
    for step in 1..=8 {
        let xs = (200 + step * 20).to_string();
        xdotool(&display, &["mousemove", "--window", &wid, &xs, "250"]);
    }
    xdotool(&display, &["mouseup", "1"]);
    std::thread::sleep(Duration::from_millis(1500));
    let turned = grab(&display);
    assert!(
        fraction_changed(&before, &turned) > 0.02,
        "the drag did not turn the view"
    );
    // XTEST keys go to the focused window (events sent to a window are marked synthetic)
    xdotool(&display, &["windowfocus", "--sync", &wid]);
    xdotool(&display, &["key", "s"]);
    std::thread::sleep(Duration::from_millis(1500));
    let superior = grab(&display);
    assert!(
        fraction_changed(&turned, &superior) > 0.02,
        "S did not change the view"
    );

    // a resize: the window follows and still shows the tractogram
    xdotool(&display, &["windowsize", &wid, "800", "560"]);
    let start = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(500));
        let g = grab(&display);
        if (g.width, g.height) == (800, 560) && picture_fraction(&g) > 0.02 {
            break;
        }
        assert!(
            viewer.child.try_wait().unwrap().is_none(),
            "the viewer died on a resize"
        );
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "after a resize the window is {}x{} with {:.3} of it drawn",
            g.width,
            g.height,
            picture_fraction(&g)
        );
    }
    assert!(viewer.child.try_wait().unwrap().is_none());
}

/// The scripted run: each shading gives its own screenshot, at the size asked, and the window
/// closes by itself; a bad file is exit 2 naming it.
#[test]
fn scripted_screenshots_follow_the_options() {
    let Some(server) = xvfb(1) else { return };
    let dir = scratch("viewer-script");
    let tck = synth(&dir);
    let mut shots = Vec::new();
    for shading in ["orientation", "illuminated", "fiber"] {
        let png = dir.join(format!("{shading}.png"));
        let mut v = start_viewer(
            &server.display,
            &[
                "view",
                tck.to_str().unwrap(),
                "--size",
                "400x300",
                "--shading",
                shading,
                "--screenshot",
                png.to_str().unwrap(),
                "--screenshot-size",
                "320x200",
                "--exit",
            ],
        );
        let status = v.child.wait().unwrap();
        assert!(status.success(), "{shading}: {status}");
        let bytes = std::fs::read(&png).unwrap();
        // IHDR: width and height
        assert_eq!(&bytes[16..24], &[0, 0, 1, 64, 0, 0, 0, 200]);
        shots.push(bytes);
    }
    assert!(shots[0] != shots[1] && shots[1] != shots[2] && shots[0] != shots[2]);

    let bad = dir.join("bad.tck");
    std::fs::write(&bad, b"mrtrix tracks\nfile: . 99\nEND\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_fiblet"))
        .args(["view", bad.to_str().unwrap(), "--exit", "--screenshot"])
        .arg(dir.join("never.png"))
        .env("DISPLAY", &server.display)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.tck"));
    assert!(!dir.join("never.png").exists());
}

/// Without a display, `view` says so in one line and writes a turntable sheet instead.
#[test]
fn without_a_display_view_writes_a_turntable() {
    let dir = scratch("viewer-headless");
    let tck = synth(&dir);
    let png = dir.join("sheet.png");
    let o = Command::new(env!("CARGO_BIN_EXE_fiblet"))
        .args([
            "view",
            tck.to_str().unwrap(),
            "--screenshot",
            png.to_str().unwrap(),
        ])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    if o.status.code() == Some(3) {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "{stderr}"
        );
        return;
    }
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("no display") && stderr.contains("sheet.png"),
        "{stderr}"
    );
    let bytes = std::fs::read(&png).unwrap();
    // 4 × 2 views of 480 × 360
    assert_eq!(&bytes[16..24], &[0, 0, 7, 128, 0, 0, 2, 208]);
}

/// The task + mesh backend in the window draws what the CPU projection draws too.
#[test]
fn the_mesh_backend_fills_the_window_too() {
    let Some(server) = xvfb(2) else { return };
    let dir = scratch("viewer-mesh");
    let tck = synth(&dir);
    let cam = dir.join("cam.json");
    let mut viewer = start_viewer(
        &server.display,
        &[
            "view",
            tck.to_str().unwrap(),
            "--size",
            "480x360",
            "--pipeline",
            "mesh",
            "--panel",
            "off",
            "--save-camera",
            cam.to_str().unwrap(),
        ],
    );
    wait_for(&cam, &mut viewer);
    let g = grab(&server.display);
    let t = fiblet_format::read(&tck).unwrap();
    let (vp, w, h) = camera(&cam);
    let ids = fiblet_gpu::cpu_raster::rasterize_polylines(&t.points, &t.offsets, vp, 480, 360);
    assert!(picture_fraction(&g) > 0.02);
    coverage_matches(&g, &ids, w, h);
}
