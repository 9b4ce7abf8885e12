//! Help texts and the README agree: the culling default of `render`, the modes of `bench
//! encode`, and every option of each command has a help line.
#![allow(clippy::unwrap_used)]

mod common;

use common::fiblet;
use std::path::Path;

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../README.md")).unwrap()
}

fn help(args: &[&str]) -> String {
    let mut a = args.to_vec();
    a.push("--help");
    let o = fiblet(&a);
    assert!(o.status.success());
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn render_culling_default_is_the_one_the_readme_gives() {
    let h = help(&["render"]);
    let default = h
        .split("--culling")
        .nth(1)
        .and_then(|t| t.split("[default: ").nth(1))
        .and_then(|t| t.split(']').next())
        .unwrap();
    assert!(
        readme().contains(&format!("`render` culls by `{default}` unless told")),
        "render --culling default {default} is not what README.md says"
    );
}

#[test]
fn bench_encode_modes_agree() {
    let h = help(&["bench", "encode"]);
    let r = readme();
    for mode in ["paper", "best", "best-fast", "best-wide"] {
        assert!(h.contains(mode), "{mode} not in bench encode --help");
    }
    assert!(r.contains("--modes paper,best,best-fast,best-wide"));
    let top = help(&["bench"]);
    assert!(!top.contains("Paper-mode encode"), "{top}");
}

/// An option line of clap's help holds its help after two spaces, or on the next, more
/// indented line: an option with neither has no doc comment.
#[test]
fn every_option_has_help() {
    for cmd in [
        &["info"][..],
        &["convert"],
        &["compare"],
        &["synth"],
        &["render"],
        &["bench", "codec"],
        &["bench", "encode"],
        &["bench", "render"],
    ] {
        let h = help(cmd);
        let lines: Vec<&str> = h.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            let t = l.trim_start();
            let indent = l.len() - t.len();
            if !t.starts_with('-') || indent == 0 || indent > 6 {
                continue;
            }
            let inline = t
                .split_once("  ")
                .is_some_and(|(_, h)| !h.trim().is_empty());
            let next = lines.get(i + 1).copied().unwrap_or("");
            let below = next.len() - next.trim_start().len() > indent && !next.trim().is_empty();
            assert!(inline || below, "{cmd:?}: option without help: {t}");
        }
    }
}
