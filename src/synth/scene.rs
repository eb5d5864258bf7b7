//! Dynamic scenes of analytic shapes. Each object maps its canonical (local)
//! surface to the world at time t by: stretch along local y, twist about
//! local y, then a rigid motion. The map is invertible in closed form, so the
//! renderer sphere-traces the canonical SDF through the inverse map, and the
//! ground truth pushes canonical surface samples through the forward map:
//! both describe exactly the same surface.
use super::shapes::Shape;
use crate::rng::Pcg32;
use glam::{DMat3, DVec3};

#[derive(Clone, Copy, Debug)]
pub enum Texture {
    Checker { cells_per_unit: f64 },
    Stripes { per_unit: f64 },
    Noise { per_unit: f64 },
}

/// Time-dependent placement; every field is linear in t unless noted.
#[derive(Clone, Debug)]
pub struct Motion {
    /// Centre at t = 0 and t = 1 (straight line between them).
    pub path: (DVec3, DVec3),
    /// Rotation axis (world) and turns over t in [0, 1].
    pub spin: (DVec3, f64),
    /// Twist in radians per unit of local y, at t = 0 and t = 1.
    pub twist: (f64, f64),
    /// Stretch along local y: 1 + amplitude * sin(2 pi t).
    pub stretch_amplitude: f64,
    /// The object exists only from this time on (a sudden appearance).
    pub appears_at: f64,
    /// A periodic swing about a pivot, after every motion above (a limb).
    pub swing: Swing,
}

/// Rotation by `amplitude * sin(2 pi (cycles t) + phase)` radians about the
/// world `axis` through the object's local point `pivot`, which stays where
/// the rest of the motion puts it (a hip or a shoulder).
#[derive(Clone, Copy, Debug)]
pub struct Swing {
    pub axis: DVec3,
    pub amplitude: f64,
    pub cycles: f64,
    pub phase: f64,
    pub pivot: DVec3,
}

impl Swing {
    pub const NONE: Swing = Swing {
        axis: DVec3::Z,
        amplitude: 0.0,
        cycles: 0.0,
        phase: 0.0,
        pivot: DVec3::ZERO,
    };
}

impl Motion {
    pub fn fixed(at: DVec3) -> Self {
        Self {
            path: (at, at),
            spin: (DVec3::Z, 0.0),
            twist: (0.0, 0.0),
            stretch_amplitude: 0.0,
            appears_at: 0.0,
            swing: Swing::NONE,
        }
    }
}

#[derive(Clone, Debug)]
pub struct Object {
    pub shape: Shape,
    pub texture: Texture,
    pub colours: [DVec3; 2],
    /// Orientation of the canonical frame at t = 0.
    pub base_rotation: DMat3,
    pub motion: Motion,
}

/// Where an object is at one time: the forward and inverse maps.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    centre: DVec3,
    rotation: DMat3,
    twist: f64,
    stretch: f64,
}

impl Pose {
    pub fn to_world(&self, q: DVec3) -> DVec3 {
        let s = DVec3::new(q.x, q.y * self.stretch, q.z);
        self.centre + self.rotation * twist(s, self.twist)
    }

    pub fn to_local(&self, p: DVec3) -> DVec3 {
        let s = twist(self.rotation.transpose() * (p - self.centre), -self.twist);
        DVec3::new(s.x, s.y / self.stretch, s.z)
    }

    /// Bound on how much the inverse map can stretch distances near the
    /// object (radius `bound`), so SDF steps stay conservative.
    fn lipschitz(&self, bound: f64) -> f64 {
        let r = bound * self.stretch.max(1.0);
        (1.0 + (self.twist * r).abs()) * (1.0 / self.stretch).max(1.0)
    }
}

fn twist(p: DVec3, rate: f64) -> DVec3 {
    let (s, c) = (rate * p.y).sin_cos();
    DVec3::new(c * p.x + s * p.z, p.y, -s * p.x + c * p.z)
}

impl Object {
    pub fn visible(&self, t: f64) -> bool {
        t >= self.motion.appears_at
    }

    pub fn pose(&self, t: f64) -> Pose {
        let m = &self.motion;
        let (axis, turns) = m.spin;
        let tau = std::f64::consts::TAU;
        let spin = DMat3::from_axis_angle(axis.normalize(), turns * tau * t);
        let pose = Pose {
            centre: m.path.0.lerp(m.path.1, t),
            rotation: spin * self.base_rotation,
            twist: m.twist.0 + (m.twist.1 - m.twist.0) * t,
            stretch: 1.0 + m.stretch_amplitude * (tau * t).sin(),
        };
        let sw = &m.swing;
        if sw.amplitude == 0.0 {
            return pose;
        }
        let angle = sw.amplitude * (tau * sw.cycles * t + sw.phase).sin();
        let rotate = DMat3::from_axis_angle(sw.axis.normalize(), angle);
        // Turn the posed object about the pivot's world position.
        let pivot = pose.to_world(sw.pivot);
        Pose {
            centre: pivot - rotate * (pivot - pose.centre),
            rotation: rotate * pose.rotation,
            ..pose
        }
    }

    /// Approximate world distance (exact up to the map's distortion; used
    /// with a Lipschitz-safe step by the tracer).
    pub fn world_sdf(&self, pose: &Pose, p: DVec3) -> f64 {
        self.shape.sdf(pose.to_local(p))
    }

    pub fn step_scale(&self, pose: &Pose) -> f64 {
        1.0 / pose.lipschitz(self.shape.bound())
    }

    /// World-space bounding sphere at this pose.
    pub fn bounding_sphere(&self, pose: &Pose) -> (DVec3, f64) {
        (
            pose.centre,
            self.shape.bound() * pose.stretch.max(1.0) + 1e-3,
        )
    }

    pub fn albedo(&self, q: DVec3) -> DVec3 {
        let pick = match self.texture {
            Texture::Checker { cells_per_unit: f } => {
                let c = (q * f).floor();
                ((c.x + c.y + c.z) as i64).rem_euclid(2) as f64
            }
            Texture::Stripes { per_unit: f } => 0.5 + 0.5 * (q.y * f * std::f64::consts::TAU).sin(),
            Texture::Noise { per_unit: f } => value_noise(q * f),
        };
        self.colours[0].lerp(self.colours[1], pick)
    }

    /// Outward world normal: the normalised gradient of the world SDF.
    pub fn world_normal(&self, pose: &Pose, p: DVec3) -> DVec3 {
        let e = 1e-6;
        let d = |o: DVec3| self.world_sdf(pose, p + o) - self.world_sdf(pose, p - o);
        DVec3::new(d(DVec3::X * e), d(DVec3::Y * e), d(DVec3::Z * e)).normalize()
    }

    /// `count` world-space surface points with normals at time t, uniform by
    /// canonical area.
    pub fn surface_samples(&self, t: f64, count: usize, rng: &mut Pcg32) -> Vec<(DVec3, DVec3)> {
        let pose = self.pose(t);
        (0..count)
            .map(|_| {
                let (q, _) = self.shape.sample(rng);
                let p = pose.to_world(q);
                (p, self.world_normal(&pose, p))
            })
            .collect()
    }
}

fn hash3(c: glam::IVec3) -> f64 {
    let mut h = (c.x as u32).wrapping_mul(0x8da6_b343)
        ^ (c.y as u32).wrapping_mul(0xd816_3841)
        ^ (c.z as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0xffff) as f64 / 65535.0
}

/// Trilinear value noise in [0, 1].
fn value_noise(p: DVec3) -> f64 {
    let cell = p.floor();
    let f = p - cell;
    let s = f * f * (DVec3::splat(3.0) - 2.0 * f);
    let c = cell.as_ivec3();
    let v = |dx, dy, dz| hash3(c + glam::IVec3::new(dx, dy, dz));
    let x00 = v(0, 0, 0) + (v(1, 0, 0) - v(0, 0, 0)) * s.x;
    let x10 = v(0, 1, 0) + (v(1, 1, 0) - v(0, 1, 0)) * s.x;
    let x01 = v(0, 0, 1) + (v(1, 0, 1) - v(0, 0, 1)) * s.x;
    let x11 = v(0, 1, 1) + (v(1, 1, 1) - v(0, 1, 1)) * s.x;
    let y0 = x00 + (x10 - x00) * s.y;
    let y1 = x01 + (x11 - x01) * s.y;
    y0 + (y1 - y0) * s.z
}

/// A named set of objects; the world is z-up and fits in [-1.3, 1.3]^3.
#[derive(Clone, Debug)]
pub struct Scene {
    pub name: &'static str,
    pub objects: Vec<Object>,
}

pub const PRESETS: &[&str] = &["simple", "occlusion", "thin", "walkers"];

/// One articulated walker: torso, head, two legs and two arms (capsules and
/// a sphere) walking in a straight line from `from` to `to` (ground points)
/// with `steps` full walk cycles.
struct Walker {
    height: f64,
    /// Radius of the torso and of the limbs.
    radius: (f64, f64),
    from: DVec3,
    to: DVec3,
    steps: f64,
    texture: Texture,
    colours: [DVec3; 2],
}

impl Walker {
    fn objects(&self) -> Vec<Object> {
        let h = self.height;
        let (r_torso, r_limb) = self.radius;
        let up = DVec3::Z;
        let forward = (self.to - self.from).normalize();
        let side = up.cross(forward);
        let vertical = DMat3::from_rotation_x(std::f64::consts::FRAC_PI_2); // local y -> world z
        let part = |shape: Shape, at: DVec3, swing: Swing| Object {
            shape,
            texture: self.texture,
            colours: self.colours,
            base_rotation: vertical,
            motion: Motion {
                path: (self.from + at, self.to + at),
                swing,
                ..Motion::fixed(DVec3::ZERO)
            },
        };
        // A capsule hanging from `top`, swinging about it.
        let limb = |top: DVec3, length: f64, phase: f64, amplitude: f64| {
            let half = 0.5 * (length - r_limb);
            part(
                Shape::Capsule {
                    half_length: half,
                    radius: r_limb,
                },
                top - up * half,
                Swing {
                    axis: side,
                    amplitude,
                    cycles: self.steps,
                    phase,
                    pivot: DVec3::new(0.0, half, 0.0),
                },
            )
        };
        let (hip, shoulder) = (0.5 * h, 0.8 * h);
        let half_torso = 0.5 * (shoulder - hip);
        let pi = std::f64::consts::PI;
        let (leg, arm) = (0.5 * h, 0.36 * h);
        let hip_side = side * (0.5 * r_torso + r_limb).max(1.2 * r_limb);
        let arm_side = side * (r_torso + 1.1 * r_limb);
        vec![
            part(
                Shape::Capsule {
                    half_length: half_torso,
                    radius: r_torso,
                },
                up * (hip + half_torso),
                Swing::NONE,
            ),
            part(
                Shape::Sphere { radius: 0.085 * h },
                up * (0.915 * h),
                Swing::NONE,
            ),
            limb(up * hip + hip_side, leg, 0.0, 0.45),
            limb(up * hip - hip_side, leg, pi, 0.45),
            limb(up * shoulder + arm_side, arm, pi, 0.5),
            limb(up * shoulder - arm_side, arm, 0.0, 0.5),
        ]
    }
}

const ORANGE: [DVec3; 2] = [DVec3::new(0.95, 0.55, 0.1), DVec3::new(0.2, 0.1, 0.05)];
const BLUE: [DVec3; 2] = [DVec3::new(0.15, 0.35, 0.9), DVec3::new(0.9, 0.9, 0.95)];
const GREEN: [DVec3; 2] = [DVec3::new(0.1, 0.7, 0.3), DVec3::new(0.95, 0.9, 0.3)];
const RED: [DVec3; 2] = [DVec3::new(0.85, 0.15, 0.2), DVec3::new(0.3, 0.05, 0.1)];

/// Lying on its side: a quarter turn about x.
fn tilt() -> DMat3 {
    DMat3::from_rotation_x(std::f64::consts::FRAC_PI_2)
}

/// One twisting, bobbing, spinning capsule: a quick test scene.
fn simple_objects() -> Vec<Object> {
    vec![Object {
        shape: Shape::Capsule {
            half_length: 0.35,
            radius: 0.3,
        },
        texture: Texture::Checker {
            cells_per_unit: 6.0,
        },
        colours: ORANGE,
        base_rotation: tilt(),
        motion: Motion {
            path: (DVec3::new(0.0, 0.0, -0.1), DVec3::new(0.0, 0.0, 0.1)),
            spin: (DVec3::Z, 0.25),
            twist: (0.0, 1.5),
            stretch_amplitude: 0.15,
            ..Motion::fixed(DVec3::ZERO)
        },
    }]
}

/// Two objects crossing in depth order, a torus appearing at t = 0.5.
fn occlusion_objects() -> Vec<Object> {
    vec![
        Object {
            shape: Shape::Sphere { radius: 0.35 },
            texture: Texture::Noise { per_unit: 8.0 },
            colours: BLUE,
            base_rotation: DMat3::IDENTITY,
            motion: Motion {
                path: (DVec3::new(-0.8, 0.3, 0.0), DVec3::new(0.8, 0.3, 0.0)),
                ..Motion::fixed(DVec3::ZERO)
            },
        },
        Object {
            shape: Shape::Cuboid {
                half: DVec3::new(0.3, 0.25, 0.3),
            },
            texture: Texture::Checker {
                cells_per_unit: 5.0,
            },
            colours: GREEN,
            base_rotation: DMat3::from_rotation_z(0.4),
            motion: Motion {
                path: (DVec3::new(0.8, -0.3, 0.05), DVec3::new(-0.8, -0.3, -0.05)),
                spin: (DVec3::Z, 0.5),
                ..Motion::fixed(DVec3::ZERO)
            },
        },
        Object {
            shape: Shape::Torus {
                major: 0.3,
                minor: 0.1,
            },
            texture: Texture::Stripes { per_unit: 4.0 },
            colours: RED,
            base_rotation: DMat3::IDENTITY,
            motion: Motion {
                path: (DVec3::new(0.0, 0.0, 0.75), DVec3::new(0.0, 0.0, 0.75)),
                spin: (DVec3::X, 0.5),
                appears_at: 0.5,
                ..Motion::fixed(DVec3::ZERO)
            },
        },
    ]
}

/// Thin parts: a slim ring, a twisting plate and a pole.
fn thin_objects() -> Vec<Object> {
    vec![
        Object {
            shape: Shape::Torus {
                major: 0.55,
                minor: 0.04,
            },
            texture: Texture::Stripes { per_unit: 10.0 },
            colours: RED,
            base_rotation: tilt(),
            motion: Motion {
                spin: (DVec3::Z, 0.5),
                ..Motion::fixed(DVec3::ZERO)
            },
        },
        Object {
            shape: Shape::Cuboid {
                half: DVec3::new(0.25, 0.5, 0.03),
            },
            texture: Texture::Checker {
                cells_per_unit: 8.0,
            },
            colours: BLUE,
            base_rotation: tilt(),
            motion: Motion {
                twist: (0.0, 2.0),
                ..Motion::fixed(DVec3::ZERO)
            },
        },
        Object {
            shape: Shape::Capsule {
                half_length: 0.6,
                radius: 0.035,
            },
            texture: Texture::Noise { per_unit: 20.0 },
            colours: GREEN,
            base_rotation: tilt(),
            motion: Motion {
                path: (DVec3::new(-0.75, 0.0, 0.0), DVec3::new(-0.75, 0.0, 0.0)),
                stretch_amplitude: 0.3,
                ..Motion::fixed(DVec3::ZERO)
            },
        },
    ]
}

/// Three articulated figures walking across most of the scene,
/// past each other (occluding from many cameras); one is thin.
fn walkers_objects() -> Vec<Object> {
    let floor = -0.55;
    let ground = |x: f64, y: f64| DVec3::new(x, y, floor);
    [
        Walker {
            height: 1.0,
            radius: (0.13, 0.06),
            from: ground(-0.9, -0.25),
            to: ground(0.9, -0.25),
            steps: 2.0,
            texture: Texture::Checker {
                cells_per_unit: 8.0,
            },
            colours: ORANGE,
        },
        Walker {
            height: 0.8,
            radius: (0.1, 0.05),
            from: ground(0.9, 0.25),
            to: ground(-0.9, 0.25),
            steps: 2.5,
            texture: Texture::Noise { per_unit: 10.0 },
            colours: BLUE,
        },
        Walker {
            height: 0.9,
            radius: (0.045, 0.025),
            from: ground(-0.5, 0.9),
            to: ground(-0.5, -0.9),
            steps: 2.0,
            texture: Texture::Stripes { per_unit: 12.0 },
            colours: GREEN,
        },
    ]
    .iter()
    .flat_map(Walker::objects)
    .collect()
}

impl Scene {
    pub fn preset(name: &str) -> Option<Scene> {
        let objects = match name {
            "simple" => simple_objects(),
            "occlusion" => occlusion_objects(),
            "thin" => thin_objects(),
            "walkers" => walkers_objects(),
            _ => return None,
        };
        let name = PRESETS.iter().find(|p| **p == name)?;
        Some(Scene { name, objects })
    }
}
