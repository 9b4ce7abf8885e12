//! A `.fiblet.zst` is the `.fiblet` it holds for every command: `render` draws the same
//! pixels and fiber ids from both (it used to decode the archive and encode it again).
#![allow(clippy::unwrap_used)]

mod common;

use common::{fiblet, scratch};
use std::process::Output;

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Exit 3 is "no usable Vulkan device": skipped, except under CI=true.
fn gpu_ran(o: &Output) -> bool {
    if o.status.code() == Some(3) {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but no usable Vulkan device: {}",
            text(o)
        );
        eprintln!("skipping: {}", text(o));
        return false;
    }
    assert!(o.status.success(), "{}", text(o));
    true
}

#[test]
fn archive_renders_bit_for_bit_like_the_plain_file() {
    let d = scratch("archive-render");
    let p = |n: &str| d.join(n).display().to_string();
    let o = fiblet(&["synth", "-o", &p("s.fiblet"), "--fibers", "300", "-q"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = fiblet(&["convert", &p("s.fiblet"), &p("s.fiblet.zst"), "-q"]);
    assert!(o.status.success(), "{}", text(&o));
    for pipeline in ["compute", "lines"] {
        let mut outs = Vec::new();
        for input in ["s.fiblet", "s.fiblet.zst"] {
            let tag = format!("{pipeline}-{}", input.replace('.', "-"));
            let (png, ids) = (p(&format!("{tag}.png")), p(&format!("{tag}.u32")));
            let o = fiblet(&[
                "render",
                &p(input),
                "-o",
                &png,
                "--ids",
                &ids,
                "--size",
                "96x64",
                "--pipeline",
                pipeline,
                "--azimuth",
                "30",
            ]);
            if !gpu_ran(&o) {
                return;
            }
            outs.push((std::fs::read(&png).unwrap(), std::fs::read(&ids).unwrap()));
        }
        assert!(
            outs[0].1.iter().any(|&b| b != 0),
            "{pipeline}: nothing drawn"
        );
        assert!(outs[0].1 == outs[1].1, "{pipeline}: fiber ids differ");
        assert!(outs[0].0 == outs[1].0, "{pipeline}: PNGs differ");
    }
}

/// `render -o -` writes the PNG to standard output, the same bytes as the file.
#[test]
fn render_writes_the_png_to_standard_output() {
    let d = scratch("render-stdout");
    let p = |n: &str| d.join(n).display().to_string();
    let o = fiblet(&["synth", "-o", &p("s.fiblet"), "--fibers", "50", "-q"]);
    assert!(o.status.success(), "{}", text(&o));
    let args = ["render", "--size", "48x32", "--pipeline", "compute"];
    let mut a = args.to_vec();
    let (input, png) = (p("s.fiblet"), p("x.png"));
    a.extend([input.as_str(), "-o", png.as_str()]);
    let o = fiblet(&a);
    if !gpu_ran(&o) {
        return;
    }
    let mut a = args.to_vec();
    a.extend([input.as_str(), "-o", "-"]);
    let o = fiblet(&a);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        o.stdout == std::fs::read(&png).unwrap(),
        "stdout differs from the PNG file"
    );
    let mut a = args.to_vec();
    a.extend([input.as_str(), "-o", png.as_str(), "-f", "--ids", "-"]);
    let o = fiblet(&a);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
}
