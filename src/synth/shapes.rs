//! Analytic shapes in their local frame: signed distance, and area-uniform
//! surface samples with exact normals.
use crate::rng::Pcg32;
use glam::DVec3;
use std::f64::consts::TAU;

#[derive(Clone, Debug)]
pub enum Shape {
    Sphere {
        radius: f64,
    },
    /// Around the local y axis.
    Torus {
        major: f64,
        minor: f64,
    },
    /// Half extents.
    Cuboid {
        half: DVec3,
    },
    /// Segment along local y from -half_length to +half_length.
    Capsule {
        half_length: f64,
        radius: f64,
    },
}

impl Shape {
    pub fn sdf(&self, p: DVec3) -> f64 {
        match *self {
            Shape::Sphere { radius } => p.length() - radius,
            Shape::Torus { major, minor } => {
                let q = glam::DVec2::new(glam::DVec2::new(p.x, p.z).length() - major, p.y);
                q.length() - minor
            }
            Shape::Cuboid { half } => {
                let q = p.abs() - half;
                q.max(DVec3::ZERO).length() + q.x.max(q.y.max(q.z)).min(0.0)
            }
            Shape::Capsule {
                half_length,
                radius,
            } => {
                let y = p.y.clamp(-half_length, half_length);
                (p - DVec3::new(0.0, y, 0.0)).length() - radius
            }
        }
    }

    /// Bounding radius around the local origin.
    pub fn bound(&self) -> f64 {
        match *self {
            Shape::Sphere { radius } => radius,
            Shape::Torus { major, minor } => major + minor,
            Shape::Cuboid { half } => half.length(),
            Shape::Capsule {
                half_length,
                radius,
            } => half_length + radius,
        }
    }

    pub fn area(&self) -> f64 {
        match *self {
            Shape::Sphere { radius } => 2.0 * TAU * radius * radius,
            Shape::Torus { major, minor } => TAU * TAU * major * minor,
            Shape::Cuboid { half } => 8.0 * (half.x * half.y + half.y * half.z + half.x * half.z),
            Shape::Capsule {
                half_length,
                radius,
            } => TAU * radius * 2.0 * half_length + 2.0 * TAU * radius * radius,
        }
    }

    /// A point uniformly distributed over the surface by area, with its outward normal.
    pub fn sample(&self, rng: &mut Pcg32) -> (DVec3, DVec3) {
        let unit_sphere = |rng: &mut Pcg32| {
            let z = rng.range_f64(-1.0, 1.0);
            let phi = rng.range_f64(0.0, TAU);
            let r = (1.0 - z * z).max(0.0).sqrt();
            DVec3::new(r * phi.cos(), z, r * phi.sin())
        };
        match *self {
            Shape::Sphere { radius } => {
                let n = unit_sphere(rng);
                (n * radius, n)
            }
            Shape::Torus { major, minor } => loop {
                // Rejection on the tube angle: area density is proportional to major + minor cos(theta).
                let theta = rng.range_f64(0.0, TAU);
                if rng.range_f64(0.0, major + minor) > major + minor * theta.cos() {
                    continue;
                }
                let phi = rng.range_f64(0.0, TAU);
                let ring = DVec3::new(phi.cos(), 0.0, phi.sin());
                let n = ring * theta.cos() + DVec3::Y * theta.sin();
                break (ring * major + n * minor, n);
            },
            Shape::Cuboid { half } => {
                let faces = [half.y * half.z, half.x * half.z, half.x * half.y];
                let pick = rng.range_f64(0.0, faces.iter().sum::<f64>());
                let axis = if pick < faces[0] {
                    0
                } else if pick < faces[0] + faces[1] {
                    1
                } else {
                    2
                };
                let sign = if rng.next_f64() < 0.5 { -1.0 } else { 1.0 };
                let mut p = DVec3::new(
                    rng.range_f64(-half.x, half.x),
                    rng.range_f64(-half.y, half.y),
                    rng.range_f64(-half.z, half.z),
                );
                let mut n = DVec3::ZERO;
                p[axis] = sign * half[axis];
                n[axis] = sign;
                (p, n)
            }
            Shape::Capsule {
                half_length,
                radius,
            } => {
                let side = TAU * radius * 2.0 * half_length;
                if rng.range_f64(0.0, self.area()) < side {
                    let phi = rng.range_f64(0.0, TAU);
                    let n = DVec3::new(phi.cos(), 0.0, phi.sin());
                    (
                        n * radius + DVec3::Y * rng.range_f64(-half_length, half_length),
                        n,
                    )
                } else {
                    let n = unit_sphere(rng);
                    let cap = if n.y >= 0.0 {
                        half_length
                    } else {
                        -half_length
                    };
                    (n * radius + DVec3::Y * cap, n)
                }
            }
        }
    }
}
