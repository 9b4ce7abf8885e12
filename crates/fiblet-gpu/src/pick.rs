//! Picking: the fiber under a pixel, from the G-buffer's fiber id and depth, and the nearest
//! point of that fiber (mm) to the 3-D point the pixel shows.

use glam::Vec3;

use crate::camera::Camera;

/// What lies under a pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pick {
    /// 0-based streamline index.
    pub fiber: u32,
    /// The 3-D point of the pixel (RAS+ mm), from its depth.
    pub surface_mm: [f32; 3],
    /// Index (within the fiber) and position of the fiber's point nearest `surface_mm`.
    pub nearest_point: u32,
    pub nearest_mm: [f32; 3],
}

/// Picks pixel (`x`, `y`) (rows top to bottom) of a frame drawn with `camera`: `ids` and
/// `depth` are the G-buffer's fiber ids (0 background) and depths, `points`/`offsets` the
/// decoded tractogram. None on background or outside the image.
pub fn pick(
    camera: &Camera,
    ids: &[u32],
    depth: &[f32],
    x: u32,
    y: u32,
    points: &[[f32; 3]],
    offsets: &[u64],
) -> Option<Pick> {
    if x >= camera.width || y >= camera.height {
        return None;
    }
    let i = (y * camera.width + x) as usize;
    let id = *ids.get(i)?;
    if id == 0 {
        return None;
    }
    let fiber = id - 1;
    let surface = crate::shade::unproject(camera, x, y, *depth.get(i)?);
    let (a, b) = (
        *offsets.get(fiber as usize)? as usize,
        *offsets.get(fiber as usize + 1)? as usize,
    );
    let (k, p) = points
        .get(a..b)?
        .iter()
        .enumerate()
        .min_by(|(_, p), (_, q)| {
            let dp = (Vec3::from(**p) - surface).length_squared();
            let dq = (Vec3::from(**q) - surface).length_squared();
            dp.total_cmp(&dq)
        })?;
    Some(Pick {
        fiber,
        surface_mm: surface.to_array(),
        nearest_point: k as u32,
        nearest_mm: *p,
    })
}
