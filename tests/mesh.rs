//! Meshing: TSDF fusion + marching cubes (+ simplification) on analytic depth maps of a
//! sphere and a torus (Chamfer to the true surface under half a voxel,
//! watertight), connected components, mesh PLY round trip, and the k-d tree
//! Chamfer against brute force.
mod common;
use glam::DVec3;
use st2dgs_vk::camera::Camera;
use st2dgs_vk::gpu::{Buffer, Recorder};
use st2dgs_vk::mesh::chamfer::{chamfer, chamfer_brute_force, KdTree};
use st2dgs_vk::mesh::decimate::decimate;
use st2dgs_vk::mesh::extract::extract;
use st2dgs_vk::mesh::{
    pixel_footprint, voxel_and_truncation, BlockMarks, FusionSettings, TriMesh, TsdfGrid,
};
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

/// Cameras on a sphere of radius 3 looking at the origin, `size` pixels square.
fn cameras(size: u32) -> Vec<Camera> {
    let mut cams = Vec::new();
    for ring in [-0.8f64, -0.3, 0.3, 0.8] {
        for k in 0..8 {
            let a = std::f64::consts::TAU * (k as f64 + 0.5 * ring) / 8.0;
            let eye = DVec3::new(
                a.cos() * ring.acos().sin(),
                a.sin() * ring.acos().sin(),
                ring,
            ) * 3.0;
            cams.push(Camera::look_at(eye, DVec3::ZERO, DVec3::Z, size, size, 0.9));
        }
    }
    cams.push(Camera::look_at(
        DVec3::new(0.0, 0.01, 3.0),
        DVec3::ZERO,
        DVec3::Z,
        size,
        size,
        0.9,
    ));
    cams.push(Camera::look_at(
        DVec3::new(0.0, 0.01, -3.0),
        DVec3::ZERO,
        DVec3::Z,
        size,
        size,
        0.9,
    ));
    cams
}

fn fuse(sdf: &dyn Fn(DVec3) -> f64, lo: f32, hi: f32, voxel: f32) -> TriMesh {
    fuse_views(sdf, lo, hi, voxel, 96).0
}

/// The surface fused from views of `size` pixels, and the allocated voxels.
fn fuse_views(
    sdf: &dyn Fn(DVec3) -> f64,
    lo: f32,
    hi: f32,
    voxel: f32,
    size: u32,
) -> (TriMesh, TsdfGrid) {
    let ctx = common::context();
    let views: Vec<(Camera, Buffer<f32>)> = cameras(size)
        .into_iter()
        .map(|cam| {
            let maps = Buffer::from_slice(&ctx, "maps", &analytic_maps(sdf, &cam)).unwrap();
            (cam, maps)
        })
        .collect();
    let cams: Vec<Camera> = views.iter().map(|v| v.0.clone()).collect();
    let settings = FusionSettings {
        resolution: Some(((hi - lo) / voxel).round() as u32),
        trunc_voxels: Some(5.0),
        ..FusionSettings::default()
    };
    let footprint = pixel_footprint(&cams, DVec3::ZERO);
    let (voxel, trunc) = voxel_and_truncation(&settings, hi - lo, footprint);
    let marks = BlockMarks::new(&ctx, [lo; 3], [hi; 3], voxel, trunc).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    for (cam, maps) in &views {
        marks
            .record_mark(&mut rec, maps, cam, DepthKind::Median)
            .unwrap();
        rec.submit().unwrap();
    }
    let volume = marks.allocate(&ctx).unwrap().unwrap();
    for (cam, maps) in &views {
        volume
            .record_integrate(&mut rec, maps, cam, DepthKind::Median)
            .unwrap();
        rec.submit().unwrap();
    }
    let grid = volume.download().unwrap();
    (extract(&grid), grid)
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

/// Points on the sphere of radius `r` about the origin.
fn sphere_points(r: f64, n: usize) -> Vec<[f32; 3]> {
    let mut rng = Pcg32::new(1);
    (0..n)
        .map(|_| {
            let v = DVec3::new(
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
            );
            (v.normalize() * r).as_vec3().to_array()
        })
        .collect()
}

#[test]
fn a_fine_band_costs_the_surface_not_the_whole_box() {
    // Voxels of 1/450 of the box and blocks of 8 voxels, both finer than a
    // pixel's footprint on the sphere (64-pixel views: ~0.035): only blocks
    // near the surface are allocated, the pixels' frusta leave no gap
    // between them (the mesh is closed), and the surface is as accurate as
    // the views allow.
    let voxel = 0.004;
    let sphere = |p: DVec3| p.length() - 0.7;
    let (mesh, grid) = fuse_views(&sphere, -0.9, 0.9, voxel, 64);
    let block = 8.0 * voxel as f64;
    let farthest = grid
        .blocks
        .iter()
        .map(|b| {
            let c = grid.centre(b.map(|c| 8 * c + 4));
            sphere(DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64)).abs()
        })
        .fold(0.0, f64::max);
    let box_voxels = (1.8 / voxel as f64).powi(3);
    let allocated = grid.tsdf.len();
    let components = mesh.components();
    println!(
        "fine band: {allocated} voxels allocated ({:.1}% of the box), blocks within {farthest:.3} of the surface, {} triangles, largest component {}",
        100.0 * allocated as f64 / box_voxels,
        mesh.triangles.len(),
        components[0].len()
    );
    // The truncation is the pixel's footprint at the box's centre (3 / fx =
    // 0.045, more than 5 voxels): the band reaches it and a footprint beside
    // the ray, plus the block's half-diagonal and a voxel of margin.
    let trunc = 0.045;
    assert!(farthest < 2.0 * trunc + 0.87 * block + 2.0 * voxel as f64);
    assert!(allocated as f64 / box_voxels < 0.35);
    assert!(mesh.is_watertight(), "the fine band's mesh has holes");
    // Voxels finer than the pixels leave a few specks of a cube or two.
    assert!(components[0].len() as f64 > 0.995 * mesh.triangles.len() as f64);
    let truth = sphere_points(0.7, 20_000);
    let c = chamfer(&mesh.sample_points(20_000, &mut Pcg32::new(2)), &truth);
    println!("fine band: Chamfer {c:?}");
    assert!(c.overall < 0.5 * trunc, "fine band: Chamfer {c:?}");
}

#[test]
fn sphere_and_torus_from_analytic_depth() {
    let voxel = 0.03;
    let sphere = |p: DVec3| p.length() - 0.7;
    let truth = sphere_points(0.7, 20_000);
    let mut rng = Pcg32::new(1);
    let mesh = fuse(&sphere, -0.9, 0.9, voxel);
    check_surface("sphere", &sphere, &truth, voxel, &mesh);
    assert_eq!(mesh.components().len(), 1);
    // Simplified within a quarter voxel: closed, one component, genus 0,
    // far fewer triangles, as accurate.
    let simple = decimate(&mesh, 0.25 * voxel);
    check_surface("sphere simplified", &sphere, &truth, voxel, &simple);
    assert_eq!(simple.components().len(), 1);
    let euler = |m: &TriMesh| {
        m.positions.len() as i64 - (m.triangles.len() * 3 / 2) as i64 + m.triangles.len() as i64
    };
    assert_eq!(euler(&simple), 2);
    assert!(
        simple.triangles.len() * 3 < mesh.triangles.len(),
        "{} of {} triangles left",
        simple.triangles.len(),
        mesh.triangles.len()
    );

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
    let simple = decimate(&mesh, 0.25 * voxel);
    check_surface("torus simplified", &torus, &truth, voxel, &simple);
    assert_eq!(euler(&simple), 0, "genus 1 kept");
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

/// A grid of the given values (x fastest), every voxel observed.
fn grid_of(dims: [u32; 3], tsdf: Vec<f32>) -> TsdfGrid {
    let n = tsdf.len();
    TsdfGrid::from_dense([0.0; 3], 1.0, dims, &tsdf, &vec![1.0; n], &vec![0; n])
}

/// Volume enclosed by a closed mesh (positive when it winds outwards).
fn signed_volume(mesh: &TriMesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let p = t.map(|v| DVec3::from_array(mesh.positions[v as usize].map(f64::from)));
            p[0].dot(p[1].cross(p[2])) / 6.0
        })
        .sum()
}

#[test]
fn marching_cubes_closes_every_case_and_winds_outwards() {
    // Each of the 256 sign patterns of one cube, with random magnitudes,
    // inside a grid that is outside everywhere else: one closed surface
    // around the inside corners, every triangle wound outwards.
    let mut rng = Pcg32::new(11);
    for case in 1..255u32 {
        for _ in 0..4 {
            let mut tsdf = vec![1.0f32; 64];
            for c in 0..8u32 {
                let v = ((1 + (c & 1)) + 4 * (1 + ((c >> 1) & 1)) + 16 * (1 + (c >> 2))) as usize;
                let m = 0.05 + rng.next_f32();
                tsdf[v] = if case >> c & 1 == 1 { -m } else { m };
            }
            let mesh = extract(&grid_of([4, 4, 4], tsdf));
            assert!(mesh.is_watertight(), "case {case:#010b}: not closed");
            assert!(
                signed_volume(&mesh) > 0.0,
                "case {case:#010b}: winds inwards"
            );
        }
    }
    // Random fields: many components and ambiguous faces, still closed, and
    // never more than five triangles per cube.
    for seed in 0..20 {
        let mut rng = Pcg32::new(100 + seed);
        let n = 10u32;
        let tsdf: Vec<f32> = (0..n * n * n)
            .map(|v| {
                let (i, j, k) = (v % n, v / n % n, v / (n * n));
                if [i, j, k].iter().any(|&c| c == 0 || c == n - 1) {
                    1.0
                } else {
                    rng.next_f32() - 0.6
                }
            })
            .collect();
        // The trilinear interpolant of the values (voxel centres at i + 0.5).
        let field = |p: DVec3| {
            let q = p - DVec3::splat(0.5);
            let c = q.floor().clamp(DVec3::ZERO, DVec3::splat(n as f64 - 2.0));
            let f = q - c;
            let mut sum = 0.0;
            for corner in 0..8u32 {
                let o = [corner & 1, corner >> 1 & 1, corner >> 2];
                let v = (c.x as u32 + o[0]) + n * (c.y as u32 + o[1]) + n * n * (c.z as u32 + o[2]);
                let w: f64 = (0..3)
                    .map(|a| if o[a] == 1 { f[a] } else { 1.0 - f[a] })
                    .product();
                sum += w * tsdf[v as usize] as f64;
            }
            sum
        };
        let mesh = extract(&grid_of([n, n, n], tsdf.clone()));
        assert!(mesh.is_watertight(), "seed {seed}: not closed");
        assert!(signed_volume(&mesh) > 0.0, "seed {seed}: winds inwards");
        // Each triangle faces up the field (towards the outside).
        let outward = mesh
            .triangles
            .iter()
            .filter(|t| {
                let p = t.map(|v| DVec3::from_array(mesh.positions[v as usize].map(f64::from)));
                let normal = (p[1] - p[0]).cross(p[2] - p[0]);
                let centre = (p[0] + p[1] + p[2]) / 3.0;
                let e = 1e-3 * normal.normalize_or_zero();
                normal.length() < 1e-9 || field(centre + e) > field(centre - e)
            })
            .count();
        assert!(
            outward as f64 >= 0.97 * mesh.triangles.len() as f64,
            "seed {seed}: {outward} of {} triangles face outwards",
            mesh.triangles.len()
        );
        assert!(mesh.triangles.len() <= 5 * ((n - 1) * (n - 1) * (n - 1)) as usize);
    }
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
