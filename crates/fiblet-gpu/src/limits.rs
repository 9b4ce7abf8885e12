//! Sizes and limits shared with the shaders, read at compile time from `shaders/limits.glsl`,
//! so each value is declared exactly once (there).

/// The GLSL header every shader includes.
pub const LIMITS_GLSL: &str = include_str!("../../../shaders/limits.glsl");

/// Fiblets tested per task workgroup.
pub const TASK_WORKGROUP: u32 = define(LIMITS_GLSL, "TASK_WORKGROUP");
/// Threads per mesh workgroup (one fiblet).
pub const MESH_WORKGROUP: u32 = define(LIMITS_GLSL, "MESH_WORKGROUP");
/// Most points per fiblet the mesh pipeline decodes.
pub const MAX_POINTS_PER_FIBLET: u32 = define(LIMITS_GLSL, "MAX_POINTS_PER_FIBLET");
pub const MESH_MAX_VERTICES: u32 = define(LIMITS_GLSL, "MESH_MAX_VERTICES");
pub const MESH_MAX_PRIMITIVES: u32 = define(LIMITS_GLSL, "MESH_MAX_PRIMITIVES");
pub const PREFIX_MAX_SLOTS: u32 = define(LIMITS_GLSL, "PREFIX_MAX_SLOTS");
/// Fiblets per task-shader draw call.
pub const FIBLETS_PER_DRAW: u32 = define(LIMITS_GLSL, "FIBLETS_PER_DRAW");
/// Workgroup edge of screen-space compute passes.
pub const SCREEN_WORKGROUP: u32 = define(LIMITS_GLSL, "SCREEN_WORKGROUP");
/// Depth pyramid levels the task shader can address.
pub const PYRAMID_MAX_LEVELS: u32 = define(LIMITS_GLSL, "PYRAMID_MAX_LEVELS");
/// 32-bit words of the counters buffer.
pub const COUNTER_WORDS: u32 = define(LIMITS_GLSL, "COUNTER_WORDS");

// The relations the shaders rely on, checked when the crate compiles.
const _: () = assert!(MAX_POINTS_PER_FIBLET < MESH_MAX_VERTICES);
const _: () = assert!(MAX_POINTS_PER_FIBLET <= MESH_MAX_PRIMITIVES);
const _: () = assert!(MAX_POINTS_PER_FIBLET - 2 + MESH_WORKGROUP <= PREFIX_MAX_SLOTS);
const _: () = assert!(FIBLETS_PER_DRAW.is_multiple_of(TASK_WORKGROUP));

/// The value of `#define NAME VALUE` in `text`; a missing or malformed line fails the build.
pub const fn define(text: &str, name: &str) -> u32 {
    let t = text.as_bytes();
    let n = name.as_bytes();
    let key = b"#define ";
    let mut i = 0;
    while i + key.len() + n.len() < t.len() {
        let mut matches = i == 0 || t[i - 1] == b'\n';
        let mut j = 0;
        while matches && j < key.len() {
            matches = t[i + j] == key[j];
            j += 1;
        }
        let mut j = 0;
        while matches && j < n.len() {
            matches = t[i + key.len() + j] == n[j];
            j += 1;
        }
        let mut p = i + key.len() + n.len();
        if matches && t[p] == b' ' {
            while p < t.len() && t[p] == b' ' {
                p += 1;
            }
            let mut value: u32 = 0;
            let mut digits = 0;
            while p < t.len() && t[p].is_ascii_digit() {
                value = value * 10 + (t[p] - b'0') as u32;
                p += 1;
                digits += 1;
            }
            assert!(digits > 0, "limits.glsl: a #define without a decimal value");
            return value;
        }
        i += 1;
    }
    panic!("limits.glsl: a #define the host needs is missing")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_defines() {
        assert_eq!(define("#define A 3\n#define AB 40\n", "AB"), 40);
        assert_eq!(define("#define A 3\n#define AB 40\n", "A"), 3);
        assert_eq!(define("#define X  7 // c\n", "X"), 7);
    }
}
