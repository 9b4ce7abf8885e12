//! The viewer's camera: orbit around a target, pan, zoom to the cursor, the six standard
//! views, perspective or orthographic; it yields the renderer's [`Camera`] for any image size,
//! and reads and writes the JSON of `fiblet render --camera`.

use fiblet_gpu::camera::{Camera, FOV_Y_DEG};
use glam::{Mat3, Mat4, Quat, Vec3};

/// Field of view of the orthographic view: a telephoto lens far away, so that every culling
/// scheme of both backends (whose frustum tests assume a perspective) works unchanged; sizes
/// differ by at most 0.2 % between the front and the back of the data.
pub const ORTHO_FOV_Y_DEG: f32 = 0.25;

/// The six standard views of neuroimaging viewers, RAS+.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StandardView {
    Left,
    Right,
    Anterior,
    Posterior,
    Superior,
    Inferior,
}

impl StandardView {
    pub const ALL: [StandardView; 6] = [
        StandardView::Left,
        StandardView::Right,
        StandardView::Anterior,
        StandardView::Posterior,
        StandardView::Superior,
        StandardView::Inferior,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StandardView::Left => "left",
            StandardView::Right => "right",
            StandardView::Anterior => "anterior",
            StandardView::Posterior => "posterior",
            StandardView::Superior => "superior",
            StandardView::Inferior => "inferior",
        }
    }

    /// The key that selects it (the initial of its name).
    pub fn key(self) -> char {
        self.name()
            .chars()
            .next()
            .unwrap_or('?')
            .to_ascii_uppercase()
    }

    /// Where the eye sits from the target, and which way is up on the screen.
    fn eye_and_up(self) -> (Vec3, Vec3) {
        match self {
            StandardView::Left => (-Vec3::X, Vec3::Z),
            StandardView::Right => (Vec3::X, Vec3::Z),
            StandardView::Anterior => (Vec3::Y, Vec3::Z),
            StandardView::Posterior => (-Vec3::Y, Vec3::Z),
            StandardView::Superior => (Vec3::Z, Vec3::Y),
            StandardView::Inferior => (-Vec3::Z, Vec3::Y),
        }
    }
}

/// Orbit camera state. `rotation` turns eye axes into world axes: the eye looks down its −z,
/// with +y up and +x right.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    pub target: Vec3,
    /// Eye to target, mm, as a perspective view at [`FOV_Y_DEG`] would stand (the
    /// orthographic view stands further back with the same framing).
    pub distance: f32,
    pub rotation: Quat,
    pub orthographic: bool,
    /// The data's bounding sphere: near and far planes, reset.
    pub centre: Vec3,
    pub radius: f32,
}

fn rotation_from(eye_dir: Vec3, up: Vec3) -> Quat {
    let back = eye_dir.normalize();
    let right = up.cross(back).normalize();
    let up = back.cross(right);
    Quat::from_mat3(&Mat3::from_cols(right, up, back))
}

impl OrbitCamera {
    /// The view `fiblet render --azimuth --elevation --zoom` gives of the box `lo`–`hi`.
    pub fn orbit(
        lo: [f32; 3],
        hi: [f32; 3],
        azimuth_deg: f32,
        elevation_deg: f32,
        zoom: f32,
    ) -> Self {
        let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
        let centre = (lo + hi) * 0.5;
        let radius = ((hi - lo).length() * 0.5).max(1e-3);
        let dir = fiblet_gpu::camera::orbit_direction(azimuth_deg, elevation_deg);
        let mut cam = OrbitCamera {
            target: centre,
            distance: 1.0,
            rotation: rotation_from(dir, Vec3::Z),
            orthographic: false,
            centre,
            radius,
        };
        cam.distance = cam.fit_distance()
            / if zoom.is_finite() && zoom > 0.0 {
                zoom
            } else {
                1.0
            };
        cam
    }

    /// The distance at which the bounding sphere fits a square view (as `Camera::orbit`
    /// frames it in the narrower direction, here the vertical one for wide windows).
    fn fit_distance(&self) -> f32 {
        self.radius / (FOV_Y_DEG.to_radians() * 0.5).sin()
    }

    /// Looks at the whole data from `view`.
    pub fn standard(&mut self, view: StandardView) {
        let (eye, up) = view.eye_and_up();
        self.rotation = rotation_from(eye, up);
        self.target = self.centre;
        self.distance = self.fit_distance();
    }

    /// Back to the first view (left, the whole data).
    pub fn reset(&mut self) {
        *self = OrbitCamera {
            orthographic: self.orthographic,
            ..OrbitCamera::orbit(
                (self.centre - Vec3::splat(self.radius / 3f32.sqrt())).into(),
                (self.centre + Vec3::splat(self.radius / 3f32.sqrt())).into(),
                0.0,
                0.0,
                1.0,
            )
        };
    }

    /// Turns around the target: `dx` about the superior axis, `dy` about the screen's
    /// horizontal axis (radians).
    pub fn rotate(&mut self, dx: f32, dy: f32) {
        let yaw = Quat::from_axis_angle(Vec3::Z, -dx);
        let pitch = Quat::from_axis_angle(Vec3::X, -dy);
        self.rotation = (yaw * self.rotation * pitch).normalize();
    }

    /// Millimetres at the target's depth per pixel of a `height`-pixel view.
    fn mm_per_pixel(&self, height: u32) -> f32 {
        2.0 * self.distance * (FOV_Y_DEG.to_radians() * 0.5).tan() / height.max(1) as f32
    }

    /// The move in mm, at the target's depth, of `dx`, `dy` pixels (y down) on the screen.
    pub fn screen_delta_mm(&self, dx: f32, dy: f32, height: u32) -> Vec3 {
        let s = self.mm_per_pixel(height);
        (dx * (self.rotation * Vec3::X) - dy * (self.rotation * Vec3::Y)) * s
    }

    /// Moves the target with the cursor: `dx`, `dy` pixels (y down) of a `height`-pixel view.
    pub fn pan(&mut self, dx: f32, dy: f32, height: u32) {
        self.target -= self.screen_delta_mm(dx, dy, height);
    }

    /// Zooms by `factor` (above 1: closer) keeping the point under pixel (`x`, `y`) of a
    /// `width` × `height` view where it is.
    pub fn zoom_at(&mut self, factor: f32, x: f32, y: f32, width: u32, height: u32) {
        if !(factor.is_finite() && factor > 0.0) {
            return;
        }
        let s = self.mm_per_pixel(height);
        let right = self.rotation * Vec3::X;
        let up = self.rotation * Vec3::Y;
        let under =
            self.target + right * (x - width as f32 * 0.5) * s + up * (height as f32 * 0.5 - y) * s;
        let kept = 1.0 / factor;
        self.distance = (self.distance * kept).clamp(self.radius * 1e-3, self.radius * 1e3);
        self.target = under + (self.target - under) * kept;
    }

    /// The renderer's camera for a `width` × `height` image.
    pub fn camera(&self, width: u32, height: u32) -> Camera {
        let (fov, distance) = if self.orthographic {
            let fov = ORTHO_FOV_Y_DEG.to_radians();
            let d = self.distance * (FOV_Y_DEG.to_radians() * 0.5).tan() / (fov * 0.5).tan();
            (fov, d)
        } else {
            (FOV_Y_DEG.to_radians(), self.distance)
        };
        let back = self.rotation * Vec3::Z;
        let up = self.rotation * Vec3::Y;
        let eye = self.target + back * distance;
        let view = Mat4::look_to_rh(eye, -back, up);
        // near and far hug the data's sphere: depth precision where the fibers are
        let depth = (self.centre - eye).dot(-back);
        let z_far = (depth + self.radius * 1.05).max(self.radius * 0.02);
        let z_near = (depth - self.radius * 1.05).max(z_far * 1e-4);
        Camera::perspective(width, height, view, fov, z_near, z_far)
    }

    /// The state in `fiblet render --camera`'s JSON (width, height, view, projection).
    pub fn to_json(&self, width: u32, height: u32) -> String {
        self.camera(width, height).to_json()
    }

    /// Takes the eye, orientation and field of view of a camera JSON (ours or
    /// `fiblet render`'s): the target is the point in front of the eye at the depth of the
    /// data's centre.
    pub fn load_json(&mut self, text: &str) -> Result<(), String> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        let matrix = |key: &str| -> Result<Mat4, String> {
            let a = v
                .get(key)
                .and_then(|m| m.as_array())
                .ok_or_else(|| format!("no \"{key}\" array"))?;
            let f: Vec<f32> = a
                .iter()
                .filter_map(|x| x.as_f64())
                .map(|x| x as f32)
                .collect();
            if f.len() != 16 || !f.iter().all(|x| x.is_finite()) {
                return Err(format!("\"{key}\" needs 16 finite numbers"));
            }
            let mut cols = [0f32; 16];
            cols.copy_from_slice(&f);
            Ok(Mat4::from_cols_array(&cols))
        };
        let view = matrix("view")?;
        let projection = matrix("projection")?;
        let inv = view.inverse();
        if !inv.is_finite() {
            return Err("\"view\" is not invertible".into());
        }
        let eye = inv.transform_point3(Vec3::ZERO);
        let right = inv.transform_vector3(Vec3::X).normalize();
        let up = inv.transform_vector3(Vec3::Y).normalize();
        let back = right.cross(up).normalize();
        let fov = 2.0 * (1.0 / projection.y_axis.y.abs()).atan();
        let depth = (self.centre - eye).dot(-back).max(self.radius * 1e-3);
        self.orthographic = fov < (ORTHO_FOV_Y_DEG * 2.0).to_radians();
        // the same framing at our field of view
        let scale = (fov * 0.5).tan() / (FOV_Y_DEG.to_radians() * 0.5).tan();
        let distance = if self.orthographic {
            depth * scale
        } else {
            depth
        };
        self.rotation = Quat::from_mat3(&Mat3::from_cols(right, up, back)).normalize();
        self.target = eye - back * depth;
        self.distance = distance * if self.orthographic { 1.0 } else { scale };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)
    use super::*;

    const LO: [f32; 3] = [-60.0, -80.0, -40.0];
    const HI: [f32; 3] = [60.0, 90.0, 70.0];

    /// The viewer's first view is `fiblet render`'s view: one picture whichever draws it.
    #[test]
    fn orbit_matches_render_camera() {
        for (az, el, zoom) in [(0.0, 0.0, 1.0), (35.0, 20.0, 1.5), (-120.0, -45.0, 0.7)] {
            let ours = OrbitCamera::orbit(LO, HI, az, el, zoom).camera(800, 600);
            let theirs = Camera::orbit(LO, HI, 800, 600, az, el, zoom);
            let p = Vec3::new(20.0, -30.0, 10.0);
            let a = ours.view_proj().project_point3(p);
            let b = theirs.view_proj().project_point3(p);
            assert!(
                (a.x - b.x).abs() < 1e-3 && (a.y - b.y).abs() < 1e-3,
                "{a} {b}"
            );
        }
    }

    #[test]
    fn standard_views_look_along_the_axes() {
        let mut c = OrbitCamera::orbit(LO, HI, 0.0, 0.0, 1.0);
        let centre = Vec3::from(LO).lerp(Vec3::from(HI), 0.5);
        for v in StandardView::ALL {
            c.standard(v);
            let cam = c.camera(400, 400);
            let (eye_dir, up) = v.eye_and_up();
            // a point towards the eye is nearer; a point "up" is above the centre on screen
            let near = cam.view_proj().project_point3(centre + eye_dir * 10.0);
            let far = cam.view_proj().project_point3(centre - eye_dir * 10.0);
            assert!(near.z < far.z, "{v:?}");
            let top = cam.view_proj().project_point3(centre + up * 10.0);
            assert!(top.y < -1e-3, "{v:?}: up is not up");
        }
        // left and right see the anterior side on opposite screen sides
        c.standard(StandardView::Left);
        let l = c
            .camera(400, 400)
            .view_proj()
            .project_point3(centre + Vec3::Y * 10.0);
        c.standard(StandardView::Right);
        let r = c
            .camera(400, 400)
            .view_proj()
            .project_point3(centre + Vec3::Y * 10.0);
        assert!(l.x * r.x < 0.0);
    }

    #[test]
    fn zoom_keeps_the_point_under_the_cursor() {
        let mut c = OrbitCamera::orbit(LO, HI, 30.0, 10.0, 1.0);
        let (w, h) = (640, 480);
        let at = (500.0, 120.0);
        let before = c.camera(w, h);
        // the point of the target's depth plane under the cursor
        let s = c.mm_per_pixel(h);
        let p = c.target
            + c.rotation * Vec3::X * (at.0 - w as f32 * 0.5) * s
            + c.rotation * Vec3::Y * (h as f32 * 0.5 - at.1) * s;
        let px = |cam: &Camera| {
            let q = cam.view_proj().project_point3(p);
            ((q.x + 1.0) * 0.5 * w as f32, (q.y + 1.0) * 0.5 * h as f32)
        };
        assert!((px(&before).0 - at.0).abs() < 0.5 && (px(&before).1 - at.1).abs() < 0.5);
        c.zoom_at(2.0, at.0, at.1, w, h);
        let after = px(&c.camera(w, h));
        assert!(
            (after.0 - at.0).abs() < 0.5 && (after.1 - at.1).abs() < 0.5,
            "{after:?}"
        );
        assert!(c.distance < OrbitCamera::orbit(LO, HI, 30.0, 10.0, 1.0).distance);
    }

    #[test]
    fn pan_moves_with_the_cursor_and_ortho_keeps_the_framing() {
        let mut c = OrbitCamera::orbit(LO, HI, 0.0, 0.0, 1.0);
        let t = c.target;
        let before = c.camera(400, 300).view_proj().project_point3(t);
        c.pan(40.0, 0.0, 300);
        let after = c.camera(400, 300).view_proj().project_point3(t);
        // the old target moved right by 40 pixels
        assert!(((after.x - before.x) * 200.0 - 40.0).abs() < 0.5);
        let p = c.target + c.rotation * Vec3::X * 30.0;
        let persp = c.camera(400, 300).view_proj().project_point3(p);
        c.orthographic = true;
        let ortho = c.camera(400, 300).view_proj().project_point3(p);
        assert!((persp.x - ortho.x).abs() < 1e-3);
    }

    #[test]
    fn camera_json_round_trips() {
        let mut c = OrbitCamera::orbit(LO, HI, 47.0, 25.0, 1.3);
        c.pan(15.0, -9.0, 300);
        let json = c.to_json(400, 300);
        let mut d = OrbitCamera::orbit(LO, HI, 0.0, 0.0, 1.0);
        d.load_json(&json).unwrap();
        let p = Vec3::new(5.0, 7.0, -3.0);
        let a = c.camera(400, 300).view_proj().project_point3(p);
        let b = d.camera(400, 300).view_proj().project_point3(p);
        assert!(
            (a.x - b.x).abs() < 1e-3 && (a.y - b.y).abs() < 1e-3,
            "{a} {b}"
        );
        // and fiblet render's own JSON
        let r = Camera::orbit(LO, HI, 400, 300, 80.0, -10.0, 1.0);
        d.load_json(&r.to_json()).unwrap();
        let a = r.view_proj().project_point3(p);
        let b = d.camera(400, 300).view_proj().project_point3(p);
        assert!(
            (a.x - b.x).abs() < 1e-3 && (a.y - b.y).abs() < 1e-3,
            "{a} {b}"
        );
        assert!(d.load_json("{\"view\": [1, 2]}").is_err());
    }
}
