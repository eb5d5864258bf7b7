//! Ray tracing of a scene at one time: one ray through each pixel centre,
//! sphere tracing per object inside its bounding sphere, Lambertian shading.
//! The background is transparent (alpha 0), so alpha is the exact mask.
use super::scene::{Object, Scene};
use crate::camera::Camera;
use crate::data::Lens;
use glam::DVec3;
use rayon::prelude::*;

const HIT_EPSILON: f64 = 1e-7;
const MAX_STEPS: usize = 600;

pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// RGBA8, row-major, top row first.
    pub rgba: Vec<u8>,
}

impl Frame {
    /// The frame as the layouts' writers take it.
    pub fn picture(&self) -> crate::data::Picture<'_> {
        crate::data::Picture {
            width: self.width,
            height: self.height,
            rgba: &self.rgba,
        }
    }

    /// The colour channels alone, RGB8 row-major.
    pub fn rgb(&self) -> Vec<u8> {
        self.rgba
            .chunks(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect()
    }

    pub fn mask_at(&self, x: u32, y: u32) -> bool {
        self.rgba[4 * (y * self.width + x) as usize + 3] > 0
    }
}

/// Distance along the ray to the object's surface, if hit.
fn trace_object(object: &Object, t: f64, origin: DVec3, dir: DVec3) -> Option<f64> {
    let pose = object.pose(t);
    let (centre, radius) = object.bounding_sphere(&pose);
    let oc = origin - centre;
    let b = oc.dot(dir);
    let disc = b * b - (oc.length_squared() - radius * radius);
    if disc < 0.0 {
        return None;
    }
    let (near, far) = (-b - disc.sqrt(), -b + disc.sqrt());
    if far < 0.0 {
        return None;
    }
    let scale = object.step_scale(&pose);
    let mut s = near.max(0.0);
    for _ in 0..MAX_STEPS {
        let d = object.world_sdf(&pose, origin + dir * s);
        if d < HIT_EPSILON {
            return Some(s);
        }
        s += d * scale;
        if s > far {
            return None;
        }
    }
    None
}

pub fn light_direction() -> DVec3 {
    DVec3::new(0.3, -0.4, 0.85).normalize()
}

pub fn render(scene: &Scene, t: f64, camera: &Camera) -> Frame {
    render_through(scene, t, camera, None)
}

/// What `camera` sees through `lens` (whose intrinsics replace the
/// camera's): the image a distorting lens takes.
pub fn render_through(scene: &Scene, t: f64, camera: &Camera, lens: Option<&Lens>) -> Frame {
    let (w, h) = (camera.width, camera.height);
    let ray = |u: f64, v: f64| match lens {
        None => camera.ray(u, v),
        Some(l) => {
            let (x, y) = l.distortion.undistort((u - l.cx) / l.fx, (v - l.cy) / l.fy);
            camera.ray(camera.fx * x + camera.cx, camera.fy * y + camera.cy)
        }
    };
    let light = light_direction();
    let rows: Vec<Vec<u8>> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut row = vec![0u8; 4 * w as usize];
            for x in 0..w {
                let (origin, dir) = ray(x as f64 + 0.5, y as f64 + 0.5);
                let hit = scene
                    .objects
                    .iter()
                    .filter(|o| o.visible(t))
                    .filter_map(|o| trace_object(o, t, origin, dir).map(|s| (s, o)))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((s, object)) = hit {
                    let pose = object.pose(t);
                    let p = origin + dir * s;
                    let n = object.world_normal(&pose, p);
                    let albedo = object.albedo(pose.to_local(p));
                    let shade = 0.3 + 0.7 * n.dot(light).max(0.0);
                    let c = (albedo * shade).clamp(DVec3::ZERO, DVec3::ONE) * 255.0;
                    let px = &mut row[4 * x as usize..4 * x as usize + 4];
                    px.copy_from_slice(&[
                        c.x.round() as u8,
                        c.y.round() as u8,
                        c.z.round() as u8,
                        255,
                    ]);
                }
            }
            row
        })
        .collect();
    Frame {
        width: w,
        height: h,
        rgba: rows.concat(),
    }
}
