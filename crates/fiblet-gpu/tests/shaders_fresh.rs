//! The committed SPIR-V under shaders/spv is what shaders/build.sh makes from the sources.
//! Needs glslangValidator (Debian `glslang-tools`); skipped without it unless CI=true.
#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

use std::path::Path;
use std::process::Command;

#[test]
fn committed_spirv_is_fresh() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let shaders = root.join("shaders");
    let have_glslang = Command::new("glslangValidator")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have_glslang {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but glslangValidator is missing: install glslang-tools"
        );
        eprintln!("skipping: glslangValidator not installed");
        return;
    }
    let out = std::env::temp_dir().join(format!("fiblet-spv-check-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new("bash")
        .arg(shaders.join("build.sh"))
        .arg(&out)
        .status()
        .expect("running shaders/build.sh");
    assert!(status.success(), "shaders/build.sh failed");
    let mut stale = Vec::new();
    let mut built = Vec::new();
    for entry in std::fs::read_dir(&out).expect("build output") {
        let path = entry.expect("dir entry").path();
        let name = path.file_name().expect("file name").to_owned();
        built.push(name.clone());
        let committed = std::fs::read(shaders.join("spv").join(&name)).unwrap_or_default();
        if committed != std::fs::read(&path).expect("built spv") {
            stale.push(name.to_string_lossy().into_owned());
        }
    }
    let _ = std::fs::remove_dir_all(&out);
    assert!(built.len() >= 7, "build.sh produced only {built:?}");
    assert!(
        stale.is_empty(),
        "stale or missing SPIR-V (run shaders/build.sh and commit shaders/spv): {stale:?}"
    );
}
