//! Pinhole cameras in the OpenCV convention (x right, y down, z forward).
//! Pixel (i, j) covers [i, i+1) x [j, j+1) in the intrinsics' frame, so its
//! centre is at (i + 0.5, j + 0.5); with cx = W/2 the optical axis meets the
//! image centre, as in the D-NeRF and 2DGS loaders.
use glam::{DMat3, DMat4, DVec3, DVec4};

#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub world_to_camera: DMat4,
}

impl Camera {
    /// A camera at `eye` looking at `target`, with world `up` pointing up in the image.
    pub fn look_at(
        eye: DVec3,
        target: DVec3,
        up: DVec3,
        width: u32,
        height: u32,
        fov_x: f64,
    ) -> Self {
        let forward = (target - eye).normalize();
        let right = forward.cross(up).normalize();
        let down = forward.cross(right);
        let rotation = DMat3::from_cols(right, down, forward).transpose();
        let translation = -(rotation * eye);
        let fx = 0.5 * width as f64 / (0.5 * fov_x).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
            world_to_camera: DMat4::from_cols(
                rotation.x_axis.extend(0.0),
                rotation.y_axis.extend(0.0),
                rotation.z_axis.extend(0.0),
                translation.extend(1.0),
            ),
        }
    }

    /// The same view at `factor` times the resolution (at least 1 pixel).
    pub fn scaled(&self, factor: f64) -> Self {
        let width = ((self.width as f64 * factor).round() as u32).max(1);
        let height = ((self.height as f64 * factor).round() as u32).max(1);
        let (sx, sy) = (
            width as f64 / self.width as f64,
            height as f64 / self.height as f64,
        );
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            world_to_camera: self.world_to_camera,
        }
    }

    /// This camera turned by `angle` (radians) about the axis through
    /// `centre` along `up`.
    pub fn orbited(&self, centre: DVec3, up: DVec3, angle: f64) -> Self {
        let turn = DMat4::from_translation(centre)
            * DMat4::from_axis_angle(up.normalize(), angle)
            * DMat4::from_translation(-centre);
        Self {
            world_to_camera: self.world_to_camera * turn.inverse(),
            ..self.clone()
        }
    }

    pub fn camera_to_world(&self) -> DMat4 {
        self.world_to_camera.inverse()
    }

    pub fn centre(&self) -> DVec3 {
        self.camera_to_world().w_axis.truncate()
    }

    /// 3x3 intrinsics, row-major.
    pub fn k(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Unit world-space direction through pixel coordinates (u, v).
    pub fn ray(&self, u: f64, v: f64) -> (DVec3, DVec3) {
        let c2w = self.camera_to_world();
        let d_cam = DVec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0);
        let d = (c2w * d_cam.extend(0.0)).truncate().normalize();
        (c2w.w_axis.truncate(), d)
    }

    /// Pixel coordinates and camera depth of a world point (None behind the camera).
    pub fn project(&self, p: DVec3) -> Option<(f64, f64, f64)> {
        let q = self.world_to_camera * DVec4::new(p.x, p.y, p.z, 1.0);
        (q.z > 1e-9).then(|| {
            (
                self.fx * q.x / q.z + self.cx,
                self.fy * q.y / q.z + self.cy,
                q.z,
            )
        })
    }

    /// Camera-to-world in the OpenGL axes D-NeRF stores (x right, y up, z back).
    pub fn camera_to_world_opengl(&self) -> DMat4 {
        self.camera_to_world() * DMat4::from_diagonal(DVec4::new(1.0, -1.0, -1.0, 1.0))
    }
}

/// The point nearest to every camera's optical axis (least squares) and the
/// mean image-up direction: what orbits turn around.
pub fn rig_centre_and_up(cameras: &[Camera]) -> ([f64; 3], [f64; 3]) {
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    let mut up = DVec3::ZERO;
    for c in cameras {
        let c2w = c.camera_to_world();
        let d = c2w.z_axis.truncate().normalize();
        let m = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += m;
        b += m * c.centre();
        up -= c2w.y_axis.truncate();
    }
    let centre = if a.determinant().abs() > 1e-9 {
        a.inverse() * b
    } else {
        DVec3::ZERO
    };
    let up = up.try_normalize().unwrap_or(DVec3::Z);
    (centre.to_array(), up.to_array())
}
