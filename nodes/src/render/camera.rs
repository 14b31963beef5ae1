//! Cameras (PVR 11.3–11.5, `Camera.cpp`). Camera space is left-handed with +Z forward
//! (`cameraToWorld = flipZ · R · T`, Imath row-vector order); an unrotated camera looks
//! down world −Z. Screen space is [-1, 1], NDC [0, 1], raster y = 0 is the bottom row.
//! Transforms are computed at `time_samples` shutter times; a point is transformed by the
//! two nearest matrices and the results are lerped (`Camera::transformPoint`).

use glam::{DMat4, DQuat, DVec2, DVec3, DVec4};

use super::volume::RayState;

/// A value sampled over shutter time [0, 1], linearly interpolated (slerp for rotations).
#[derive(Clone, Debug, PartialEq)]
pub struct Curve<T> {
    pub samples: Vec<(f64, T)>,
}

impl<T: Copy> Curve<T> {
    pub fn constant(v: T) -> Self {
        Curve { samples: vec![(0.0, v)] }
    }
    pub fn interpolate_with(&self, t: f64, lerp: impl Fn(T, T, f64) -> T) -> T {
        let s = &self.samples;
        let i = s.partition_point(|x| x.0 <= t);
        if i == 0 {
            return s[0].1;
        }
        if i == s.len() {
            return s[s.len() - 1].1;
        }
        let (lo, hi) = (s[i - 1], s[i]);
        lerp(lo.1, hi.1, (t - lo.0) / (hi.0 - lo.0))
    }
}

impl Curve<DVec3> {
    pub fn at(&self, t: f64) -> DVec3 {
        self.interpolate_with(t, |a, b, f| a * (1.0 - f) + b * f)
    }
}

impl Curve<DQuat> {
    pub fn at(&self, t: f64) -> DQuat {
        self.interpolate_with(t, |a, b, f| a.slerp(b, f))
    }
}

impl Curve<f64> {
    pub fn at(&self, t: f64) -> f64 {
        self.interpolate_with(t, |a, b, f| a * (1.0 - f) + b * f)
    }
}

/// Imath `Euler(x, y, z, XYZ).toQuat()`: X applied first, then Y, then Z. Radians.
pub fn euler_xyz(r: DVec3) -> DQuat {
    DQuat::from_rotation_z(r.z) * DQuat::from_rotation_y(r.y) * DQuat::from_rotation_x(r.x)
}

/// An Imath row-vector matrix given by rows, as a glam (column-vector) matrix.
fn imath(rows: [[f64; 4]; 4]) -> DMat4 {
    DMat4::from_cols_array_2d(&rows)
}

#[derive(Clone, Debug, PartialEq)]
pub enum Projection {
    Perspective { fov_degrees: f64, near: f64, far: f64 },
    Spherical,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub projection: Projection,
    pub position: Curve<DVec3>,
    pub orientation: Curve<DQuat>,
    pub resolution: [usize; 2],
    pub time_samples: usize,
    camera_to_world: Vec<DMat4>,
    world_to_camera: Vec<DMat4>,
    world_to_screen: Vec<DMat4>,
    world_to_raster: Vec<DMat4>,
    raster_to_world: Vec<DMat4>,
    screen_to_raster: DMat4,
    raster_to_screen: DMat4,
    /// Every time sample has the same camera-to-world matrix (a still camera), so every
    /// derived matrix repeats too.
    still: bool,
    /// Every world→camera matrix has the last row (0, 0, 0, 1) exactly: projecting by it
    /// divides by exactly 1, so an affine transform gives the same bits without dividing.
    w2c_affine: bool,
    /// The resolution as floats, for lookups that test raster bounds.
    raster_size: [f64; 2],
}

impl Camera {
    pub fn new(
        projection: Projection,
        position: Curve<DVec3>,
        orientation: Curve<DQuat>,
        resolution: [usize; 2],
        time_samples: usize,
    ) -> Camera {
        let mut c = Camera {
            projection,
            position,
            orientation,
            resolution,
            time_samples: time_samples.max(1),
            camera_to_world: vec![],
            world_to_camera: vec![],
            world_to_screen: vec![],
            world_to_raster: vec![],
            raster_to_world: vec![],
            screen_to_raster: DMat4::IDENTITY,
            raster_to_screen: DMat4::IDENTITY,
            still: true,
            w2c_affine: false,
            raster_size: [0.0; 2],
        };
        c.recompute();
        c
    }

    fn sample_time(&self, i: usize) -> f64 {
        if self.time_samples == 1 {
            0.0
        } else {
            (i as f32 / (self.time_samples - 1) as f32) as f64
        }
    }

    fn recompute(&mut self) {
        let (w, h) = (self.resolution[0] as f64, self.resolution[1] as f64);
        self.raster_size = [w, h];
        // screenToNdc = translate(1, 1, 0) · scale(0.5, 0.5, 1); ndcToRaster = scale(w, h, 1).
        let screen_to_ndc =
            DMat4::from_scale(DVec3::new(0.5, 0.5, 1.0)) * DMat4::from_translation(DVec3::new(1.0, 1.0, 0.0));
        let ndc_to_raster = DMat4::from_scale(DVec3::new(w, h, 1.0));
        self.screen_to_raster = ndc_to_raster * screen_to_ndc;
        self.raster_to_screen = self.screen_to_raster.inverse();
        let flip_z = DMat4::from_scale(DVec3::new(1.0, 1.0, -1.0));
        for i in 0..self.time_samples {
            let t = self.sample_time(i);
            let rot = DMat4::from_quat(self.orientation.at(t));
            let trans = DMat4::from_translation(self.position.at(t));
            let c2w = trans * rot * flip_z;
            let w2c = c2w.inverse();
            self.camera_to_world.push(c2w);
            self.world_to_camera.push(w2c);
            if let Projection::Perspective { fov_degrees, near, far } = self.projection {
                let inv_tan = 1.0 / (fov_degrees.to_radians() / 2.0).tan();
                let aspect = w / h;
                let persp = imath([
                    [1.0, 0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, far / (far - near), 1.0],
                    [0.0, 0.0, -far * near / (far - near), 0.0],
                ]);
                let fov = DMat4::from_scale(DVec3::new(inv_tan / aspect, inv_tan, 1.0));
                let w2s = fov * persp * w2c;
                self.world_to_screen.push(w2s);
                let w2r = self.screen_to_raster * w2s;
                self.world_to_raster.push(w2r);
                self.raster_to_world.push(w2r.inverse());
            }
        }
        self.still = self.camera_to_world.windows(2).all(|w| w[0] == w[1]);
        self.w2c_affine = self.world_to_camera.iter().all(|m| m.row(3) == glam::DVec4::W);
    }

    /// PVR `Camera::transformPoint`: transform by the two nearest time samples, lerp.
    fn transform(&self, p: DVec3, m: &[DMat4], time: f64) -> DVec3 {
        self.transform_by(p, m, time, false)
    }

    /// `transform`; `affine` (every matrix's last row is (0, 0, 0, 1)) skips the divide by
    /// w = 1, which changes no bit of a finite point.
    #[inline]
    fn transform_by(&self, p: DVec3, m: &[DMat4], time: f64, affine: bool) -> DVec3 {
        let apply = |m: &DMat4| if affine { m.transform_point3(p) } else { m.project_point3(p) };
        let n = self.time_samples;
        // A still camera's samples are equal matrices: project once. (The lerp of a
        // point with itself can differ from it in the last bit; the point itself is
        // what a still camera means.)
        if n == 1 || self.still {
            return apply(&m[0]);
        }
        let step = 1.0 / (n - 1) as f32 as f64;
        let slice = time / step;
        let first = (slice.floor().max(0.0) as usize).min(n - 1);
        let second = (slice.ceil().max(0.0) as usize).min(n - 1);
        let f = slice - first as f64;
        let a = apply(&m[first]);
        let b = apply(&m[second]);
        a * (1.0 - f) + b * f
    }

    pub fn position_at(&self, time: f64) -> DVec3 {
        self.position.at(time)
    }

    pub fn world_to_camera(&self, p: DVec3, time: f64) -> DVec3 {
        self.transform_by(p, &self.world_to_camera, time, self.w2c_affine)
    }

    pub fn camera_to_world(&self, p: DVec3, time: f64) -> DVec3 {
        self.transform(p, &self.camera_to_world, time)
    }

    pub fn world_to_raster(&self, p: DVec3, time: f64) -> DVec3 {
        match self.projection {
            Projection::Perspective { .. } => self.transform(p, &self.world_to_raster, time),
            Projection::Spherical => self.spherical_raster(self.world_to_camera(p, time)),
        }
    }

    /// A spherical camera's raster position of camera-space point `cs`.
    fn spherical_raster(&self, cs: DVec3) -> DVec3 {
        let r = cs.length();
        let ss = if r == 0.0 {
            DVec3::ZERO
        } else {
            let lon = cs.x.atan2(cs.z);
            let lat = std::f64::consts::FRAC_PI_2 - (cs.y / r).acos();
            DVec3::new(lon / std::f64::consts::PI, lat / std::f64::consts::FRAC_PI_2, r)
        };
        self.screen_to_raster.transform_point3(ss)
    }

    /// How a still camera sees `ray` (`None` for a moving one, whose interpolated
    /// projections of a line are not a line).
    pub fn line(&self, ray: &RayState) -> Option<CameraLine> {
        if !(self.time_samples == 1 || self.still) || !self.w2c_affine {
            return None;
        }
        let w2c = &self.world_to_camera[0];
        // Spherical cameras have no raster matrix: their raster position comes from cs.
        let w2r = self.world_to_raster.first().copied().unwrap_or(DMat4::ZERO);
        Some(CameraLine {
            cs_o: w2c.transform_point3(ray.origin),
            cs_d: w2c.transform_vector3(ray.dir),
            rs_o: w2r * ray.origin.extend(1.0),
            rs_d: w2r * ray.dir.extend(0.0),
            position: self.position_at(ray.time),
        })
    }

    pub fn raster_to_world(&self, p: DVec3, time: f64) -> DVec3 {
        match self.projection {
            Projection::Perspective { .. } => self.transform(p, &self.raster_to_world, time),
            Projection::Spherical => {
                let ss = self.raster_to_screen.transform_point3(p);
                // PVR's sphereToCart works in float.
                let rho = ss.z as f32;
                let phi = (ss.x * std::f64::consts::PI) as f32;
                let theta = (0.5 * std::f64::consts::PI - ss.y * std::f64::consts::FRAC_PI_2) as f32;
                let cs = DVec3::new(
                    (rho * phi.sin() * theta.sin()) as f64,
                    (rho * theta.cos()) as f64,
                    (rho * phi.cos() * theta.sin()) as f64,
                );
                self.camera_to_world(cs, time)
            }
        }
    }

    /// The same camera with other clip planes (the Modeler's frustum fitting).
    pub fn with_clip(&self, near: f64, far: f64) -> Camera {
        let projection = match self.projection {
            Projection::Perspective { fov_degrees, .. } => Projection::Perspective { fov_degrees, near, far },
            Projection::Spherical => Projection::Spherical,
        };
        Camera::new(projection, self.position.clone(), self.orientation.clone(), self.resolution, self.time_samples)
    }

    /// Screen → world per time sample (perspective cameras).
    pub fn screen_to_world_matrices(&self) -> Vec<DMat4> {
        self.world_to_screen.iter().map(|m| m.inverse()).collect()
    }

    pub fn camera_to_world_matrices(&self) -> &[DMat4] {
        &self.camera_to_world
    }

    /// The raster's width and height (`resolution`, as floats).
    #[inline]
    pub fn raster_size(&self) -> [f64; 2] {
        self.raster_size
    }

    /// Perspective cameras cannot see behind themselves (PVR `canTransformNegativeCamZ`).
    pub fn clips_behind(&self) -> bool {
        matches!(self.projection, Projection::Perspective { .. })
    }

    pub fn describe(&self) -> String {
        let kind = match self.projection {
            Projection::Perspective { fov_degrees, .. } => {
                format!("perspective, fov {fov_degrees}°")
            }
            Projection::Spherical => "spherical".into(),
        };
        format!("{kind}, {}x{}", self.resolution[0], self.resolution[1])
    }
}

/// A ray as a still camera sees it (`Camera::line`): camera space is an affine map and
/// raster space a projective one of world space, so along the ray both are lines in t
/// (raster space in homogeneous coordinates), found once per ray. Points differ from
/// `world_to_camera` and `world_to_raster` of `ray.at(t)` in rounding only.
#[derive(Clone, Copy, Debug)]
pub struct CameraLine {
    cs_o: DVec3,
    cs_d: DVec3,
    rs_o: DVec4,
    rs_d: DVec4,
    /// The camera's position at the ray's time.
    pub position: DVec3,
}

impl CameraLine {
    #[inline]
    pub fn cs_at(&self, t: f64) -> DVec3 {
        self.cs_o + self.cs_d * t
    }

    /// The raster position's x and y at t (`Camera::world_to_raster`'s, bit for bit; no
    /// division for the depth, which no caller reads); `camera` is the one that made the line.
    #[inline]
    pub fn raster_at(&self, camera: &Camera, t: f64) -> DVec2 {
        match camera.projection {
            Projection::Perspective { .. } => {
                let h = self.rs_o + self.rs_d * t;
                DVec2::new(h.x, h.y) / h.w
            }
            Projection::Spherical => camera.spherical_raster(self.cs_at(t)).truncate(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A spot light's camera as the reference scenes place the key light.
    fn key_camera() -> Camera {
        Camera::new(
            Projection::Perspective { fov_degrees: 20.0, near: 1.0, far: 100.0 },
            Curve::constant(DVec3::new(-10.0, 10.0, 10.0)),
            Curve::constant(euler_xyz(DVec3::new(-0.61, -0.785, 0.2))),
            [256, 256],
            2,
        )
    }

    #[test]
    fn affine_world_to_camera_gives_the_projected_bits() {
        let cam = key_camera();
        assert!(cam.w2c_affine);
        let mut rng = crate::util::rand::Rand48::new(2);
        for _ in 0..10_000 {
            let p = DVec3::new(rng.nextf_range(-9.0, 9.0), rng.nextf_range(-9.0, 9.0), rng.nextf_range(-9.0, 9.0));
            let want = cam.world_to_camera[0].project_point3(p);
            assert_eq!(
                cam.world_to_camera(p, rng.nextf()).to_array().map(f64::to_bits),
                want.to_array().map(f64::to_bits)
            );
        }
    }

    #[test]
    fn a_still_cameras_line_follows_the_ray() {
        let (spot, rot) = (key_camera(), euler_xyz(DVec3::new(-0.61, -0.785, 0.2)));
        let sphere = Camera::new(
            Projection::Spherical,
            Curve::constant(DVec3::new(3.0, 4.0, 5.0)),
            Curve::constant(rot),
            [64, 32],
            2,
        );
        let ray = RayState::primary(DVec3::new(0.5, -0.3, 9.0), DVec3::new(-0.1, 0.05, -1.0).normalize(), 0.25);
        for cam in [&spot, &sphere] {
            let line = cam.line(&ray).expect("a still camera has a line");
            assert_eq!(line.position, cam.position_at(0.25));
            for i in 0..50 {
                let t = i as f64 * 0.4;
                let (cs, rs) = (cam.world_to_camera(ray.at(t), 0.25), cam.world_to_raster(ray.at(t), 0.25));
                assert!((line.cs_at(t) - cs).length() < 1e-12 * cs.length().max(1.0), "{t}");
                let err = (line.raster_at(cam, t) - rs.truncate()).length();
                assert!(err < 1e-9 * rs.truncate().length().max(1.0), "{t}: {} vs {rs}", line.raster_at(cam, t));
            }
        }
        // A moving camera's interpolated projections of a line are no line.
        let moving = Camera::new(
            Projection::Perspective { fov_degrees: 20.0, near: 1.0, far: 100.0 },
            Curve { samples: vec![(0.0, DVec3::ZERO), (1.0, DVec3::X)] },
            Curve::constant(DQuat::IDENTITY),
            [64, 64],
            2,
        );
        assert!(moving.line(&ray).is_none());
    }

    fn persp(pos: DVec3) -> Camera {
        Camera::new(
            Projection::Perspective { fov_degrees: 45.0, near: 1.0, far: 100.0 },
            Curve::constant(pos),
            Curve::constant(DQuat::IDENTITY),
            [320, 240],
            2,
        )
    }

    #[test]
    fn unrotated_camera_looks_down_negative_z() {
        let c = persp(DVec3::new(0.0, 0.25, 6.0));
        let cs = c.world_to_camera(DVec3::new(0.0, 0.25, 0.0), 0.0);
        assert!((cs - DVec3::new(0.0, 0.0, 6.0)).length() < 1e-12);
        // The centre of the image looks at the point straight ahead.
        let r = c.world_to_raster(DVec3::new(0.0, 0.25, 0.0), 0.0);
        assert!((r.x - 160.0).abs() < 1e-9 && (r.y - 120.0).abs() < 1e-9);
    }

    #[test]
    fn raster_y_zero_is_the_bottom_row() {
        let c = persp(DVec3::ZERO);
        let below = c.world_to_raster(DVec3::new(0.0, -1.0, -5.0), 0.0);
        assert!(below.y < 120.0);
        // Vertical fov 45°: the top edge of the image is at tan(22.5°) · depth.
        let top = c.world_to_raster(DVec3::new(0.0, (22.5f64).to_radians().tan() * 5.0, -5.0), 0.0);
        assert!((top.y - 240.0).abs() < 1e-9);
    }

    #[test]
    fn raster_to_world_inverts_world_to_raster() {
        let c = persp(DVec3::new(1.0, 2.0, 3.0));
        let p = DVec3::new(0.3, 1.1, -4.0);
        let r = c.world_to_raster(p, 0.0);
        assert!((c.raster_to_world(r, 0.0) - p).length() < 1e-9);
    }

    #[test]
    fn spherical_camera_round_trips_directions() {
        let c = Camera::new(
            Projection::Spherical,
            Curve::constant(DVec3::new(10.0, 10.0, 10.0)),
            Curve::constant(DQuat::IDENTITY),
            [640, 480],
            2,
        );
        let p = DVec3::new(0.5, -0.2, 0.1);
        let r = c.world_to_raster(p, 0.0);
        let dist = (p - DVec3::splat(10.0)).length();
        assert!((r.z - dist).abs() < 1e-9, "screen z is the distance");
        let q = c.raster_to_world(DVec3::new(r.x, r.y, dist), 0.0);
        assert!((q - p).length() < 1e-4, "{q} vs {p}");
    }
}
