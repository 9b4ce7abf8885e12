//! The orbit camera of `render` and `bench render`: RAS+ millimetres → Vulkan clip space.

use glam::{Mat4, Vec3};

/// Vertical field of view of every view.
pub const FOV_Y_DEG: f32 = 40.0;

/// The box around the finite points (lo, hi), or ±1 mm around the origin when there is none:
/// what the views are framed on.
pub fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            if p[k].is_finite() {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if lo[0] > hi[0] {
        return ([-1.0; 3], [1.0; 3]);
    }
    (lo, hi)
}

/// The unit vector from the target to the eye of [`Camera::orbit`]'s view.
pub fn orbit_direction(azimuth_deg: f32, elevation_deg: f32) -> Vec3 {
    let az = azimuth_deg.to_radians();
    let el = elevation_deg.clamp(-89.0, 89.0).to_radians();
    Vec3::new(-el.cos() * az.cos(), -el.cos() * az.sin(), el.sin())
}

/// A camera: matrices plus what culling needs to know about them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    /// World (RAS+ mm) → eye; the eye looks down −z with +y up.
    pub view: Mat4,
    /// Eye → Vulkan clip (y down in normalized device coordinates, depth 0 at the near plane).
    pub projection: Mat4,
    pub z_near: f32,
    pub z_far: f32,
    pub fov_y_rad: f32,
}

impl Camera {
    /// Looks at the centre of the box `lo`–`hi` from `azimuth_deg` around the superior (+z)
    /// axis (0: from the left, −x; 90: from the front... see below) and `elevation_deg` above the
    /// axial plane, far enough that the bounding sphere fits the view at `zoom` 1; a larger
    /// `zoom` moves closer (the view may then clip the tractogram).
    ///
    /// Azimuth 0 puts the eye on −x (a left sagittal view), 90 on −y (seen from behind).
    pub fn orbit(
        lo: [f32; 3],
        hi: [f32; 3],
        width: u32,
        height: u32,
        azimuth_deg: f32,
        elevation_deg: f32,
        zoom: f32,
    ) -> Camera {
        let lo = Vec3::from(lo);
        let hi = Vec3::from(hi);
        let centre = (lo + hi) * 0.5;
        let radius = ((hi - lo).length() * 0.5).max(1e-3);
        let aspect = width.max(1) as f32 / height.max(1) as f32;
        let fov_y = FOV_Y_DEG.to_radians();
        let half_x = ((fov_y * 0.5).tan() * aspect).atan();
        let half_min = (fov_y * 0.5).min(half_x);
        let zoom = if zoom.is_finite() && zoom > 0.0 {
            zoom
        } else {
            1.0
        };
        let distance = radius / half_min.sin() / zoom;
        let eye = centre + orbit_direction(azimuth_deg, elevation_deg) * distance;
        let view = Mat4::look_at_rh(eye, centre, Vec3::Z);
        let z_near = (distance - radius * 1.05).max(radius * 0.01);
        let z_far = distance + radius * 1.05;
        Camera::perspective(width, height, view, fov_y, z_near, z_far)
    }

    /// A perspective camera of vertical field `fov_y` (radians) behind `view`, for a
    /// `width` × `height` image, with the given near and far planes (mm from the eye).
    pub fn perspective(
        width: u32,
        height: u32,
        view: Mat4,
        fov_y: f32,
        z_near: f32,
        z_far: f32,
    ) -> Camera {
        let aspect = width.max(1) as f32 / height.max(1) as f32;
        let mut projection = Mat4::perspective_rh(fov_y, aspect, z_near, z_far);
        // Vulkan's y axis points down.
        projection.y_axis.y = -projection.y_axis.y;
        Camera {
            width,
            height,
            view,
            projection,
            z_near,
            z_far,
            fov_y_rad: fov_y,
        }
    }

    pub fn view_proj(&self) -> Mat4 {
        self.projection * self.view
    }

    /// Half fields of view (x, y) in radians.
    pub fn half_fov(&self) -> (f32, f32) {
        let half_y = self.fov_y_rad * 0.5;
        let aspect = self.width.max(1) as f32 / self.height.max(1) as f32;
        ((half_y.tan() * aspect).atan(), half_y)
    }

    /// The camera as JSON: width, height, view and projection as 16 numbers, column-major.
    pub fn to_json(&self) -> String {
        let m = |m: &Mat4| {
            m.to_cols_array()
                .iter()
                .map(|v| format!("{v:e}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "{{\n  \"width\": {},\n  \"height\": {},\n  \"space\": \"RAS+ mm to Vulkan clip \
             (y down, depth 0..1)\",\n  \"view\": [{}],\n  \"projection\": [{}]\n}}\n",
            self.width,
            self.height,
            m(&self.view),
            m(&self.projection)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_projects_to_screen_centre_and_up_is_up() {
        let c = Camera::orbit([0.0; 3], [100.0; 3], 200, 100, 30.0, 10.0, 1.0);
        let p = c.view_proj().project_point3(Vec3::splat(50.0));
        assert!(p.x.abs() < 1e-4 && p.y.abs() < 1e-4 && p.z > 0.0 && p.z < 1.0);
        // superior is towards the top of the image: negative NDC y
        let top = c.view_proj().project_point3(Vec3::new(50.0, 50.0, 90.0));
        assert!(top.y < 0.0);
        // every corner of the box is inside the view at zoom 1
        for k in 0..8 {
            let corner = Vec3::new(
                if k & 1 == 0 { 0.0 } else { 100.0 },
                if k & 2 == 0 { 0.0 } else { 100.0 },
                if k & 4 == 0 { 0.0 } else { 100.0 },
            );
            let q = c.view_proj().project_point3(corner);
            assert!(q.x.abs() <= 1.0 && q.y.abs() <= 1.0 && (0.0..=1.0).contains(&q.z));
        }
        assert!(c.to_json().contains("\"projection\""));
    }
}
