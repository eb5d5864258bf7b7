//! Initialisation: point clouds, random boxes and the visual hull.
use st2dgs_vk::data::{load_images, load_views, Split};
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::synth::{write_dataset, Format, Scene, SynthOptions};
use st2dgs_vk::train::{init_from_points, random_init, visual_hull};

#[test]
fn point_cloud_scales_follow_neighbour_distances() {
    // A regular grid with spacing 0.1: three nearest neighbours at 0.1.
    let mut pts = Vec::new();
    for i in 0..10 {
        for j in 0..10 {
            for k in 0..10 {
                pts.push([
                    i as f32 * 0.1,
                    j as f32 * 0.1,
                    k as f32 * 0.1,
                    0.5,
                    0.5,
                    0.5,
                ]);
            }
        }
    }
    let s = init_from_points(&pts, &mut Pcg32::new(1)).unwrap();
    s.validate().unwrap();
    for ls in &s.log_scales {
        assert!((ls.exp() - 0.1).abs() < 1e-4, "scale {}", ls.exp());
    }
    assert!(s
        .opacity_logits
        .iter()
        .all(|&l| (1.0 / (1.0 + (-l).exp()) - 0.1).abs() < 1e-6));
    assert!(s
        .colors
        .chunks(48)
        .all(|c| c[..3].iter().all(|v| v.abs() < 1e-6))); // grey = SH 0
    let r = random_init(500, [-1.0, -2.0, 0.0], [1.0, 0.0, 3.0], &mut Pcg32::new(2)).unwrap();
    assert_eq!(r.len(), 500);
    for m in r.means.chunks(3) {
        assert!(
            (-1.0..=1.0).contains(&m[0])
                && (-2.0..=0.0).contains(&m[1])
                && (0.0..=3.0).contains(&m[2])
        );
    }
    assert!(init_from_points(&[], &mut Pcg32::new(1)).is_err());
    assert!(init_from_points(&[[f32::NAN; 6]], &mut Pcg32::new(1))
        .unwrap_err()
        .to_string()
        .contains("not finite"));
}

#[test]
fn visual_hull_hugs_the_synthetic_object() {
    let dir = std::env::temp_dir().join(format!("st2dgs-init-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = SynthOptions {
        format: Format::Panoptic,
        width: 80,
        height: 60,
        frames: 1,
        cameras: 10,
        gt_points: 100,
        ..SynthOptions::default()
    };
    write_dataset(&dir, &opts, &mut |_| {}).unwrap();
    let views = load_views(&dir, Split::Train).unwrap();
    let images = load_images(&views).unwrap();
    let cams: Vec<_> = views.iter().map(|v| v.camera.clone()).collect();
    let (s, lo, hi) = visual_hull(&cams, &images, 48, 3, 1.0, &mut Pcg32::new(3)).unwrap();
    assert!(s.len() > 100, "{} points", s.len());
    let scene = Scene::preset("simple").unwrap();
    let near_surface = |s: &st2dgs_vk::splat::Surfels| {
        s.means
            .chunks(3)
            .filter(|m| {
                let p = glam::DVec3::new(m[0] as f64, m[1] as f64, m[2] as f64);
                let d = scene
                    .objects
                    .iter()
                    .map(|o| o.world_sdf(&o.pose(0.0), p))
                    .fold(f64::MAX, f64::min);
                d > -0.1 && d < 0.25
            })
            .count()
    };
    let near = near_surface(&s);
    assert!(
        near as f64 > 0.9 * s.len() as f64,
        "{near} of {} hull points near the surface",
        s.len()
    );
    for k in 0..3 {
        assert!(
            lo[k] < hi[k] && lo[k] > -2.0 && hi[k] < 2.0,
            "hull box {lo:?} {hi:?}"
        );
    }
    // Three of the ten views see no foreground (as monocular video sees a
    // moving part only sometimes): the strict hull is empty, a hull asking
    // for foreground in 60% of the views keeps the object.
    let mut partial = images.clone();
    for img in partial.iter_mut().take(3) {
        img.rgba.chunks_mut(4).for_each(|px| px[3] = 0);
    }
    let err = visual_hull(&cams, &partial, 48, 3, 1.0, &mut Pcg32::new(3)).unwrap_err();
    assert!(err.to_string().contains("empty"), "{err}");
    let (tolerant, _, _) = visual_hull(&cams, &partial, 48, 3, 0.6, &mut Pcg32::new(3)).unwrap();
    assert!(
        tolerant.len() as f64 > 0.5 * s.len() as f64,
        "{} of {} points",
        tolerant.len(),
        s.len()
    );
    let near = near_surface(&tolerant);
    assert!(
        near as f64 > 0.8 * tolerant.len() as f64,
        "{near} of {} tolerant hull points near the surface",
        tolerant.len()
    );
}
