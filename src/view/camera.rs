//! An orbit camera around a mesh: yaw/pitch about a target, distance, pan, perspective.
//! Conventions: world = the scan's RAS millimetres, +Z (superior) up; the default view looks
//! from anterior (+Y) so the patient's left is on the screen's right, as in an anatomical
//! front view.

use glam::camera::rh::{proj::directx, view::look_at_mat4};
use glam::{Mat4, Vec3};

/// The viewer's camera: it circles `target` at `distance`, always upright (+Z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    /// The point looked at and orbited about (mm, world).
    pub target: Vec3,
    /// Radius of the sphere that must fit the view (mm).
    pub radius: f32,
    /// Eye to target (mm).
    pub distance: f32,
    /// Rotation about +Z (radians); 0 looks from +Y toward -Y.
    pub yaw: f32,
    /// Elevation above the XY plane (radians), within ±89°.
    pub pitch: f32,
    /// Vertical field of view (radians); [`OrbitCamera::framing`] uses 40°.
    pub fov_y: f32,
    /// Viewport width / height.
    pub aspect: f32,
}

const MAX_PITCH: f32 = 89.0 * std::f32::consts::PI / 180.0;

impl OrbitCamera {
    /// Frames the axis-aligned box `[lo, hi]` from the front, slightly from above.
    pub fn framing(lo: Vec3, hi: Vec3, aspect: f32) -> Self {
        let fov_y = 40f32.to_radians();
        let radius = ((hi - lo).length() * 0.5).max(1e-3);
        let mut camera = Self {
            target: (lo + hi) * 0.5,
            radius,
            distance: 0.0,
            yaw: 0.0,
            pitch: 15f32.to_radians(),
            fov_y,
            aspect: aspect.max(1e-3),
        };
        camera.distance = camera.fitting_distance();
        camera
    }

    /// The distance at which the bounding sphere fits both the height and the width.
    fn fitting_distance(&self) -> f32 {
        let half = (self.fov_y * 0.5).tan() * self.aspect.min(1.0);
        self.radius / half.atan().sin()
    }

    /// Where the camera is (mm, world).
    pub fn eye(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + self.distance * Vec3::new(-sy * cp, cy * cp, sp)
    }

    /// World → view matrix (right-handed, looking at the target, +Z up).
    pub fn view(&self) -> Mat4 {
        look_at_mat4(self.eye(), self.target, Vec3::Z)
    }

    /// Depth range from the bounding sphere, so zooming never clips the mesh.
    pub fn projection(&self) -> Mat4 {
        let near = (self.distance - self.radius * 1.5).max(self.distance * 0.01);
        let far = self.distance + self.radius * 1.5;
        // WebGPU's clip space: depth in [0, 1], y up.
        directx::perspective(self.fov_y, self.aspect, near, far)
    }

    /// World → clip space: projection × view.
    pub fn view_projection(&self) -> Mat4 {
        self.projection() * self.view()
    }

    /// Rotates by a drag of `(dx, dy)` pixels in a viewport `height` pixels tall.
    pub fn orbit(&mut self, dx: f32, dy: f32, height: f32) {
        let per_pixel = std::f32::consts::PI / height.max(1.0);
        self.yaw -= dx * per_pixel;
        self.pitch = (self.pitch + dy * per_pixel).clamp(-MAX_PITCH, MAX_PITCH);
    }

    /// Moves the target so that what was under the cursor follows a drag of `(dx, dy)` pixels.
    pub fn pan(&mut self, dx: f32, dy: f32, height: f32) {
        let view = self.view();
        let right = view.row(0).truncate();
        let up = view.row(1).truncate();
        let mm_per_pixel = 2.0 * self.distance * (self.fov_y * 0.5).tan() / height.max(1.0);
        self.target += (-dx * right + dy * up) * mm_per_pixel;
    }

    /// `factor` > 1 moves closer; the distance stays within sensible bounds of the mesh size.
    pub fn zoom(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance / factor).clamp(self.radius * 0.05, self.radius * 50.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn project(m: Mat4, p: Vec3) -> Vec3 {
        let c = m * p.extend(1.0);
        c.truncate() / c.w
    }

    #[test]
    fn framed_box_corners_are_inside_the_view_and_depth_range() {
        let (lo, hi) = (Vec3::new(-40.0, 10.0, 5.0), Vec3::new(60.0, 90.0, 70.0));
        for aspect in [0.5, 1.0, 2.0] {
            let cam = OrbitCamera::framing(lo, hi, aspect);
            let m = cam.view_projection();
            for corner in 0..8 {
                let p = Vec3::new(
                    if corner & 1 == 0 { lo.x } else { hi.x },
                    if corner & 2 == 0 { lo.y } else { hi.y },
                    if corner & 4 == 0 { lo.z } else { hi.z },
                );
                let ndc = project(m, p);
                assert!(ndc.x.abs() <= 1.0 && ndc.y.abs() <= 1.0, "{aspect} {ndc}");
                assert!((0.0..=1.0).contains(&ndc.z), "{aspect} depth {}", ndc.z);
            }
        }
    }

    #[test]
    fn default_view_is_anatomical_front_with_patient_left_on_the_right() {
        let cam = OrbitCamera::framing(Vec3::splat(-1.0), Vec3::splat(1.0), 1.0);
        let m = cam.view_projection();
        // RAS: +X is the patient's right, so it must land on the screen's left.
        assert!(project(m, Vec3::X).x < project(m, -Vec3::X).x);
        // Superior is up.
        assert!(project(m, Vec3::Z).y > project(m, -Vec3::Z).y);
        // The eye is anterior (+Y).
        assert!(cam.eye().y > 0.0);
    }

    #[test]
    fn orbit_pan_and_zoom_behave() {
        let mut cam = OrbitCamera::framing(Vec3::splat(-1.0), Vec3::splat(1.0), 1.0);
        let d = cam.distance;
        cam.zoom(2.0);
        assert!((cam.distance - d / 2.0).abs() < 1e-5);
        cam.zoom(f32::NAN);
        assert!((cam.distance - d / 2.0).abs() < 1e-5);
        cam.orbit(0.0, 1e6, 500.0);
        assert!(cam.pitch <= MAX_PITCH && cam.eye().is_finite());
        let before = cam.target;
        // Dragging right moves the target left on screen: the scene follows the cursor.
        let m0 = cam.view_projection();
        cam.pan(100.0, 0.0, 500.0);
        let moved = project(cam.view_projection(), before);
        assert!(moved.x > project(m0, before).x);
    }
}
