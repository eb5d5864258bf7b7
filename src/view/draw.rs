//! What the splatting rasterizer does not draw, drawn on the host with a
//! depth buffer: a triangle mesh (grey, lit from the camera, both sides)
//! and points (surfel centres as small discs). Pixel centres are at
//! (i + 0.5, j + 0.5), as the rasterizer's; triangles with a corner behind
//! the near plane are left out.
use crate::camera::Camera;
use crate::mesh::TriMesh;
use glam::{DMat4, DVec4, Vec3};

/// Points nearer the camera than this (in scene units) are not drawn.
const NEAR: f32 = 1e-4;

/// An RGB image with a depth per pixel.
pub struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<[u8; 3]>,
    depth: Vec<f32>,
}

/// A point in camera space (OpenCV axes) and where it lands on the image.
#[derive(Clone, Copy)]
struct Projected {
    camera: Vec3,
    u: f32,
    v: f32,
}

fn project(w2c: &DMat4, camera: &Camera, p: [f32; 3]) -> Projected {
    let q = *w2c * DVec4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
    let z = q.z.max(1e-30);
    Projected {
        camera: Vec3::new(q.x as f32, q.y as f32, q.z as f32),
        u: (camera.fx * q.x / z + camera.cx) as f32,
        v: (camera.fy * q.y / z + camera.cy) as f32,
    }
}

impl Canvas {
    pub fn new(width: u32, height: u32, background: [u8; 3]) -> Self {
        let n = (width * height) as usize;
        Self {
            width,
            height,
            rgb: vec![background; n],
            depth: vec![f32::INFINITY; n],
        }
    }

    /// Row-major RGB8.
    pub fn into_rgb(self) -> Vec<u8> {
        self.rgb.into_iter().flatten().collect()
    }

    /// Writes `colour` at pixel `i` when `z` is nearer than what is there.
    fn put(&mut self, i: usize, z: f32, colour: [u8; 3]) {
        if z < self.depth[i] {
            self.depth[i] = z;
            self.rgb[i] = colour;
        }
    }

    /// `mesh` seen by `camera`: grey, shaded by how squarely each point
    /// faces the camera (vertex normals, interpolated perspective-correctly).
    pub fn mesh(&mut self, camera: &Camera, mesh: &TriMesh) {
        let w2c = camera.world_to_camera;
        let rotation = glam::DMat3::from_mat4(w2c).as_mat3();
        let points: Vec<Projected> = mesh
            .positions
            .iter()
            .map(|&p| project(&w2c, camera, p))
            .collect();
        let normals: Vec<Vec3> = if mesh.normals.len() == mesh.positions.len() {
            mesh.normals
                .iter()
                .map(|&n| rotation * Vec3::from_array(n))
                .collect()
        } else {
            vec![Vec3::ZERO; mesh.positions.len()]
        };
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| i as usize);
            let corners = [points[a], points[b], points[c]];
            if corners.iter().any(|p| p.camera.z <= NEAR) {
                continue;
            }
            let mut n = [normals[a], normals[b], normals[c]];
            if n.iter().all(|v| *v == Vec3::ZERO) {
                let face = (corners[1].camera - corners[0].camera)
                    .cross(corners[2].camera - corners[0].camera);
                n = [face; 3];
            }
            self.triangle(&corners, &n);
        }
    }

    fn triangle(&mut self, p: &[Projected; 3], normals: &[Vec3; 3]) {
        let edge = |a: Projected, b: Projected, x: f32, y: f32| {
            (b.u - a.u) * (y - a.v) - (b.v - a.v) * (x - a.u)
        };
        let area = edge(p[0], p[1], p[2].u, p[2].v);
        if area.abs() < 1e-12 || !area.is_finite() {
            return;
        }
        let lo = |f: fn(&Projected) -> f32| p.iter().map(f).fold(f32::MAX, f32::min);
        let hi = |f: fn(&Projected) -> f32| p.iter().map(f).fold(f32::MIN, f32::max);
        let x0 = (lo(|q| q.u) - 0.5).ceil().max(0.0) as i64;
        let x1 = ((hi(|q| q.u) - 0.5).floor() as i64).min(self.width as i64 - 1);
        let y0 = (lo(|q| q.v) - 0.5).ceil().max(0.0) as i64;
        let y1 = ((hi(|q| q.v) - 0.5).floor() as i64).min(self.height as i64 - 1);
        let inverse_z = p.map(|q| 1.0 / q.camera.z);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                // Barycentric weights of the corners (each opposite an edge).
                let w = [
                    edge(p[1], p[2], px, py) / area,
                    edge(p[2], p[0], px, py) / area,
                    edge(p[0], p[1], px, py) / area,
                ];
                if w.iter().any(|&v| v < 0.0) {
                    continue;
                }
                // Screen-space weights to camera-space ones: through 1/z.
                let s: [f32; 3] = [0, 1, 2].map(|k| w[k] * inverse_z[k]);
                let sum = s[0] + s[1] + s[2];
                let z = 1.0 / sum;
                let n = (normals[0] * s[0] + normals[1] * s[1] + normals[2] * s[2]) * z;
                // A light along the optical axis.
                let facing = n.normalize_or_zero().z.abs();
                let grey = (255.0 * (0.15 + 0.75 * facing)).round() as u8;
                self.put((y as u32 * self.width + x as u32) as usize, z, [grey; 3]);
            }
        }
    }

    /// Discs of `radius` pixels at `points` in their `colours`.
    pub fn points(
        &mut self,
        camera: &Camera,
        points: &[[f32; 3]],
        colours: &[[u8; 3]],
        radius: f32,
    ) {
        let w2c = camera.world_to_camera;
        let r = radius.max(0.5);
        for (&p, &colour) in points.iter().zip(colours) {
            let q = project(&w2c, camera, p);
            if q.camera.z <= NEAR {
                continue;
            }
            let x0 = (q.u - r - 0.5).ceil().max(0.0) as i64;
            let x1 = ((q.u + r - 0.5).floor() as i64).min(self.width as i64 - 1);
            let y0 = (q.v - r - 0.5).ceil().max(0.0) as i64;
            let y1 = ((q.v + r - 0.5).floor() as i64).min(self.height as i64 - 1);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let (dx, dy) = (x as f32 + 0.5 - q.u, y as f32 + 0.5 - q.v);
                    if dx * dx + dy * dy <= r * r {
                        self.put(
                            (y as u32 * self.width + x as u32) as usize,
                            q.camera.z,
                            colour,
                        );
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// A UV sphere of radius `r` about the origin.
    fn sphere(r: f32, rings: u32, segments: u32) -> TriMesh {
        let mut m = TriMesh::default();
        for i in 0..=rings {
            let theta = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..segments {
                let phi = std::f32::consts::TAU * j as f32 / segments as f32;
                let n = [
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ];
                m.positions.push(n.map(|v| v * r));
            }
        }
        let at = |i: u32, j: u32| i * segments + j % segments;
        for i in 0..rings {
            for j in 0..segments {
                m.triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                m.triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        m.compute_normals();
        m
    }

    fn camera() -> Camera {
        Camera::look_at(
            DVec3::new(0.0, -4.0, 0.0),
            DVec3::ZERO,
            DVec3::Z,
            96,
            80,
            0.6,
        )
    }

    #[test]
    fn a_sphere_covers_its_silhouette_without_holes_and_nothing_else() {
        let cam = camera();
        let mut canvas = Canvas::new(cam.width, cam.height, [0, 0, 0]);
        canvas.mesh(&cam, &sphere(1.0, 48, 96));
        // The silhouette of a unit sphere 4 away: a disc of angular radius
        // asin(1/4) about the image centre.
        let radius = cam.fx * (1.0f64 / 4.0).asin().tan();
        let mut inside = 0;
        for y in 0..cam.height {
            for x in 0..cam.width {
                let i = (y * cam.width + x) as usize;
                let d = (x as f64 + 0.5 - cam.cx).hypot(y as f64 + 0.5 - cam.cy);
                if d < radius - 1.0 {
                    assert!(canvas.depth[i].is_finite(), "a hole at ({x}, {y})");
                    assert!(canvas.rgb[i][0] > 30, "({x}, {y}) unlit");
                    inside += 1;
                } else if d > radius + 1.0 {
                    assert!(canvas.depth[i].is_infinite(), "({x}, {y}) outside is drawn");
                }
            }
        }
        assert!(inside > 300, "{inside}");
        // The middle pixel sees the sphere's front at distance 3, facing the
        // camera: the brightest grey.
        let mid = (cam.height / 2 * cam.width + cam.width / 2) as usize;
        assert!(
            (canvas.depth[mid] - 3.0).abs() < 0.01,
            "{}",
            canvas.depth[mid]
        );
        assert!(canvas.rgb[mid][0] >= 225, "{:?}", canvas.rgb[mid]);
    }

    #[test]
    fn points_are_discs_and_the_nearer_one_shows() {
        let cam = camera();
        let mut canvas = Canvas::new(cam.width, cam.height, [9, 9, 9]);
        // Two points on the optical axis: the nearer (red) drawn first.
        canvas.points(
            &cam,
            &[[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]],
            &[[255, 0, 0], [0, 0, 255]],
            3.0,
        );
        // A point behind the camera draws nothing.
        canvas.points(&cam, &[[0.0, -5.0, 0.0]], &[[0, 255, 0]], 3.0);
        let pixel = |x: u32, y: u32| canvas.rgb[(y * cam.width + x) as usize];
        let (cx, cy) = (cam.cx as u32, cam.cy as u32);
        assert_eq!(pixel(cx, cy), [255, 0, 0]);
        assert_eq!(pixel(cx + 2, cy), [255, 0, 0]);
        assert_eq!(pixel(cx + 4, cy), [9, 9, 9]);
        let drawn = canvas.rgb.iter().filter(|c| **c != [9, 9, 9]).count();
        // A disc of radius 3 covers about 9.4 pi pixels.
        assert!((24..=36).contains(&drawn), "{drawn}");
        assert!(canvas.rgb.iter().all(|c| *c != [0, 255, 0]));
    }
}
