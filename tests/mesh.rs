//! Meshing: TSDF fusion + marching tetrahedra on analytic depth maps of a
//! sphere and a torus (Chamfer to the true surface under half a voxel,
//! watertight), connected components, mesh PLY round trip, and the k-d tree
//! Chamfer against brute force.
mod common;
use glam::DVec3;
use st2dgs_vk::camera::Camera;
use st2dgs_vk::gpu::{Buffer, Recorder};
use st2dgs_vk::mesh::chamfer::{chamfer, chamfer_brute_force, KdTree};
use st2dgs_vk::mesh::extract::extract;
use st2dgs_vk::mesh::{TriMesh, TsdfVolume};
use st2dgs_vk::render::DepthKind;
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::channel;

/// Distance along a ray to a surface given by its signed distance function
/// (sphere tracing, then bisection), if it is hit.
fn trace(sdf: &dyn Fn(DVec3) -> f64, o: DVec3, d: DVec3) -> Option<f64> {
    let mut t = 0.0;
    for _ in 0..400 {
        let s = sdf(o + d * t);
        if s < 1e-7 {
            return Some(t);
        }
        t += s;
        if t > 20.0 {
            return None;
        }
    }
    None
}

/// Rendered planes of an analytic surface: alpha 1 and camera-z depth where hit.
fn analytic_maps(sdf: &dyn Fn(DVec3) -> f64, cam: &Camera) -> Vec<f32> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let n = w * h;
    let mut maps = vec![0.0f32; channel::ALL * n];
    let c2w = cam.camera_to_world();
    for j in 0..h {
        for i in 0..w {
            let (o, d) = cam.ray(i as f64 + 0.5, j as f64 + 0.5);
            if let Some(t) = trace(sdf, o, d) {
                let p = o + d * t;
                let z = (c2w.inverse() * p.extend(1.0)).z;
                let px = j * w + i;
                maps[channel::ALPHA * n + px] = 1.0;
                maps[channel::MEDIAN_DEPTH * n + px] = z as f32;
                maps[channel::DEPTH * n + px] = z as f32;
                for c in 0..3 {
                    maps[c * n + px] = 0.5;
                }
            }
        }
    }
    maps
}

/// Cameras on a sphere of radius 3 looking at the origin.
fn cameras() -> Vec<Camera> {
    let mut cams = Vec::new();
    for ring in [-0.8f64, -0.3, 0.3, 0.8] {
        for k in 0..8 {
            let a = std::f64::consts::TAU * (k as f64 + 0.5 * ring) / 8.0;
            let eye = DVec3::new(
                a.cos() * ring.acos().sin(),
                a.sin() * ring.acos().sin(),
                ring,
            ) * 3.0;
            cams.push(Camera::look_at(eye, DVec3::ZERO, DVec3::Z, 96, 96, 0.9));
        }
    }
    cams.push(Camera::look_at(
        DVec3::new(0.0, 0.01, 3.0),
        DVec3::ZERO,
        DVec3::Z,
        96,
        96,
        0.9,
    ));
    cams.push(Camera::look_at(
        DVec3::new(0.0, 0.01, -3.0),
        DVec3::ZERO,
        DVec3::Z,
        96,
        96,
        0.9,
    ));
    cams
}

fn fuse(sdf: &dyn Fn(DVec3) -> f64, lo: f32, hi: f32, voxel: f32) -> TriMesh {
    let ctx = common::context();
    let volume = TsdfVolume::new(&ctx, [lo; 3], [hi; 3], voxel, 5.0 * voxel).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    for cam in cameras() {
        let maps = Buffer::from_slice(&ctx, "maps", &analytic_maps(sdf, &cam)).unwrap();
        volume
            .record_integrate(&mut rec, &maps, &cam, DepthKind::Median)
            .unwrap();
        rec.submit().unwrap();
    }
    extract(&volume.download().unwrap())
}

fn check_surface(
    name: &str,
    sdf: &dyn Fn(DVec3) -> f64,
    truth: &[[f32; 3]],
    voxel: f32,
    mesh: &TriMesh,
) {
    assert!(mesh.is_watertight(), "{name}: mesh is not watertight");
    let worst = mesh
        .positions
        .iter()
        .map(|p| sdf(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).abs())
        .fold(0.0, f64::max);
    let samples = mesh.sample_points(20_000, &mut Pcg32::new(2));
    let c = chamfer(&samples, truth);
    println!(
        "{name}: {} triangles, Chamfer accuracy {:.5} completeness {:.5} overall {:.5} (voxel {voxel}), worst vertex {worst:.5}",
        mesh.triangles.len(),
        c.accuracy,
        c.completeness,
        c.overall
    );
    assert!(c.overall < 0.5 * voxel as f64, "{name}: Chamfer {c:?}");
    assert!(
        worst < 2.0 * voxel as f64,
        "{name}: a vertex {worst} off the surface"
    );
    // Normals point outwards (the gradient of the distance).
    let outward = mesh
        .positions
        .iter()
        .zip(&mesh.normals)
        .filter(|(p, n)| {
            let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let e = 1e-4;
            let g = DVec3::new(
                sdf(p + DVec3::X * e) - sdf(p - DVec3::X * e),
                sdf(p + DVec3::Y * e) - sdf(p - DVec3::Y * e),
                sdf(p + DVec3::Z * e) - sdf(p - DVec3::Z * e),
            );
            g.dot(DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64)) > 0.0
        })
        .count();
    assert!(
        outward as f64 > 0.99 * mesh.positions.len() as f64,
        "{name}: normals inwards"
    );
}

#[test]
fn sphere_and_torus_from_analytic_depth() {
    let voxel = 0.03;
    let sphere = |p: DVec3| p.length() - 0.7;
    let mut rng = Pcg32::new(1);
    let truth: Vec<[f32; 3]> = (0..20_000)
        .map(|_| {
            let v = DVec3::new(
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
            )
            .normalize()
                * 0.7;
            v.as_vec3().to_array()
        })
        .collect();
    let mesh = fuse(&sphere, -0.9, 0.9, voxel);
    check_surface("sphere", &sphere, &truth, voxel, &mesh);
    assert_eq!(mesh.components().len(), 1);

    let (big, small) = (0.6, 0.22);
    let torus = |p: DVec3| {
        let q = (p.x * p.x + p.y * p.y).sqrt() - big;
        (q * q + p.z * p.z).sqrt() - small
    };
    let truth: Vec<[f32; 3]> = (0..20_000)
        .map(|_| {
            let (u, v) = (
                rng.next_f64() * std::f64::consts::TAU,
                rng.next_f64() * std::f64::consts::TAU,
            );
            let r = big + small * v.cos();
            [
                (r * u.cos()) as f32,
                (r * u.sin()) as f32,
                (small * v.sin()) as f32,
            ]
        })
        .collect();
    let mesh = fuse(&torus, -0.95, 0.95, voxel);
    check_surface("torus", &torus, &truth, voxel, &mesh);
    // One component, genus 1: V - E + F = 0.
    assert_eq!(mesh.components().len(), 1);
    let edges = mesh.triangles.len() * 3 / 2;
    assert_eq!(
        mesh.positions.len() as i64 - edges as i64 + mesh.triangles.len() as i64,
        0
    );

    // PLY round trip keeps vertices and triangles.
    let dir = std::env::temp_dir().join(format!("st2dgs-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    mesh.write_ply(&dir.join("torus.ply")).unwrap();
    let (positions, triangles) = st2dgs_vk::splat::ply::read_mesh(&dir.join("torus.ply")).unwrap();
    assert_eq!(positions, mesh.positions);
    assert_eq!(triangles, mesh.triangles);
}

#[test]
fn components_keep_the_largest() {
    let quad = |o: f32, size: f32| {
        (
            vec![
                [o, 0.0, 0.0],
                [o + size, 0.0, 0.0],
                [o + size, size, 0.0],
                [o, size, 0.0],
            ],
            vec![[0u32, 1, 2], [0, 2, 3]],
        )
    };
    let mut mesh = TriMesh::default();
    for (o, s, extra) in [(0.0, 1.0, 3), (5.0, 1.0, 0), (9.0, 1.0, 1)] {
        let (p, t) = quad(o, s);
        let base = mesh.positions.len() as u32;
        mesh.positions.extend(p);
        mesh.triangles.extend(t.iter().map(|t| t.map(|v| v + base)));
        for _ in 0..extra {
            mesh.triangles.push([base, base + 1, base + 2]);
        }
    }
    let comps = mesh.components();
    assert_eq!(
        comps.iter().map(|c| c.len()).collect::<Vec<_>>(),
        vec![5, 3, 2]
    );
    let kept = mesh.keep_largest_components(2);
    assert_eq!(kept.triangles.len(), 8);
    assert_eq!(kept.positions.len(), 8);
    assert!(kept.positions.iter().all(|p| p[0] < 5.0 || p[0] >= 9.0));
}

#[test]
fn kd_tree_chamfer_matches_brute_force() {
    let mut rng = Pcg32::new(5);
    for (n, m) in [(1, 1), (7, 300), (2000, 1500)] {
        let cloud = |rng: &mut Pcg32, k: usize| -> Vec<[f32; 3]> {
            (0..k)
                .map(|_| [rng.next_f32(), rng.next_f32() * 2.0, rng.next_f32() - 0.5])
                .collect()
        };
        let (a, b) = (cloud(&mut rng, n), cloud(&mut rng, m));
        let tree = KdTree::new(&b);
        for p in &a {
            let brute = b
                .iter()
                .map(|q| {
                    let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                })
                .fold(f32::INFINITY, f32::min)
                .sqrt();
            assert_eq!(tree.nearest(*p), brute, "nearest neighbour of {p:?}");
        }
        let (fast, slow) = (chamfer(&a, &b), chamfer_brute_force(&a, &b));
        for (x, y) in [
            (fast.accuracy, slow.accuracy),
            (fast.completeness, slow.completeness),
            (fast.overall, slow.overall),
        ] {
            assert!(
                (x - y).abs() <= 1e-12 * y.abs().max(1e-12),
                "{fast:?} vs {slow:?}"
            );
        }
    }
    // Identical clouds are at distance 0.
    let a: Vec<[f32; 3]> = (0..50).map(|i| [i as f32, 0.0, 1.0]).collect();
    assert_eq!(chamfer(&a, &a).overall, 0.0);
}
