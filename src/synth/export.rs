//! Writes a synthetic scene as a dataset: the rig or the moving camera, the
//! rendered views and the ground truth; the layouts' own writers
//! (`data::*Writer`) store the views.
use super::render::{render, render_through};
use super::scene::{Object, Scene};
use crate::camera::Camera;
use crate::data::{
    ColmapWriter, DataError, Distortion, DnerfWriter, HyperNerfWriter, Lens, N3dvWriter,
    NerfstudioWriter, PanopticWriter, Split,
};
use crate::fsutil::{write_file, FileError};
use crate::rng::Pcg32;
use crate::splat::ply::{self, Vertices};
use glam::DVec3;
use std::fmt::Write as _;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("unknown preset {0:?} (choose one of: {list})", list = super::PRESETS.join(", "))]
    UnknownPreset(String),
    #[error("{0}")]
    BadOption(String),
    #[error(transparent)]
    File(#[from] FileError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Ply(#[from] ply::PlyError),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Monocular: one moving camera, one view per timestamp (transforms_*.json + PNG).
    #[value(name = "dnerf")]
    DNerf,
    /// Multi-view: a ring of fixed cameras, every camera at every timestamp
    /// (train_meta.json, test_meta.json, ims/, seg/, init_pt_cld.npz).
    Panoptic,
    /// The ring as nerfstudio's transforms.json: one folder of images and
    /// masks per camera, a per-frame time, an OPENCV lens with distortion,
    /// test cameras in test_filenames, the point cloud as sparse_pc.ply.
    Nerfstudio,
    /// The ring's training cameras as a binary COLMAP model with one image
    /// per camera (frame 0) over images/camNN/<frame>.jpg, an OPENCV lens,
    /// masks/<image>.png and points3D of frame 0.
    Colmap,
    /// As `colmap`, the model in COLMAP's text format.
    #[value(name = "colmap-text")]
    ColmapText,
    /// The ring as Neu3D / N3DV: camNN.mp4 (lossless H.264 through ffmpeg)
    /// and poses_bounds.npy; cam00 is the first test camera, the training
    /// cameras follow.
    N3dv,
    /// One moving camera as HyperNeRF / Nerfies: camera/<id>.json with the
    /// lens, images in rgb/2x/ (the camera files at full size), a
    /// scene.json normalisation and the frame-0 points as points.npy.
    #[value(name = "hypernerf")]
    HyperNerf,
}

#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub preset: String,
    pub format: Format,
    pub width: u32,
    pub height: u32,
    pub frames: u32,
    /// Training cameras of the ring (Panoptic format).
    pub cameras: u32,
    /// Test cameras (Panoptic) or test views (D-NeRF).
    pub test_views: u32,
    pub gt_points: usize,
    pub seed: u64,
    /// The layouts with a lens (nerfstudio, COLMAP, HyperNeRF) get zero
    /// distortion coefficients instead of `LENS_DISTORTION`.
    pub pinhole: bool,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            preset: "simple".into(),
            format: Format::DNerf,
            width: 200,
            height: 200,
            frames: 24,
            cameras: 12,
            test_views: 4,
            gt_points: 20_000,
            seed: 0,
            pinhole: false,
        }
    }
}

pub const FOV_X: f64 = 0.6911112070083618; // D-NeRF's camera_angle_x
const RIG_RADIUS: f64 = 3.2;

/// Camera on a sphere around the origin, looking at it, world z up.
fn orbit_camera(azimuth: f64, elevation: f64, opts: &SynthOptions) -> Camera {
    let eye = RIG_RADIUS
        * DVec3::new(
            elevation.cos() * azimuth.cos(),
            elevation.cos() * azimuth.sin(),
            elevation.sin(),
        );
    Camera::look_at(eye, DVec3::ZERO, DVec3::Z, opts.width, opts.height, FOV_X)
}

fn time_of(frame: u32, frames: u32) -> f64 {
    if frames <= 1 {
        0.0
    } else {
        frame as f64 / (frames - 1) as f64
    }
}

/// The largest image side `synth` writes (a training image's four f32
/// planes at 8192² are 1 GiB).
pub const MAX_SIDE: u32 = 8192;
/// The most views (frames x cameras) and ground-truth points per frame.
pub const MAX_VIEWS: usize = 100_000;
pub const MAX_GT_POINTS: usize = 10_000_000;

/// Writes the dataset and the ground truth under `out`; returns the files written.
pub fn write_dataset(
    out: &Path,
    opts: &SynthOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let scene = Scene::preset(&opts.preset)
        .ok_or_else(|| SynthError::UnknownPreset(opts.preset.clone()))?;
    if opts.width == 0 || opts.height == 0 || opts.frames == 0 {
        return Err(SynthError::BadOption(
            "width, height and frames must be at least 1".into(),
        ));
    }
    if opts.width.max(opts.height) > MAX_SIDE {
        return Err(SynthError::BadOption(format!(
            "{}x{}: images are at most {MAX_SIDE} pixels a side",
            opts.width, opts.height
        )));
    }
    let views = opts.frames as u64 * opts.cameras.max(1) as u64;
    if views > MAX_VIEWS as u64 || opts.gt_points > MAX_GT_POINTS {
        return Err(SynthError::BadOption(format!(
            "{} frames x {} cameras, {} ground-truth points: at most {MAX_VIEWS} views and {MAX_GT_POINTS} points",
            opts.frames, opts.cameras, opts.gt_points
        )));
    }
    if opts.format != Format::DNerf && opts.cameras == 0 {
        return Err(SynthError::BadOption(
            "the multi-view format needs at least one camera".into(),
        ));
    }
    let mut rng = Pcg32::new(opts.seed);
    let mut files = 0;
    match opts.format {
        Format::DNerf => files += write_dnerf(out, &scene, opts, &mut rng, progress)?,
        Format::Panoptic => files += write_panoptic(out, &scene, opts, &mut rng, progress)?,
        Format::Nerfstudio => files += write_nerfstudio(out, &scene, opts, &mut rng, progress)?,
        Format::N3dv => files += write_n3dv(out, &scene, opts, &mut rng, progress)?,
        Format::HyperNerf => files += write_hypernerf(out, &scene, opts, &mut rng, progress)?,
        Format::Colmap | Format::ColmapText => {
            let text = opts.format == Format::ColmapText;
            files += write_colmap(out, &scene, opts, text, &mut rng, progress)?
        }
    }
    files += write_ground_truth(out, &scene, opts, &mut rng, progress)?;
    Ok(files)
}

fn write_dnerf(
    out: &Path,
    scene: &Scene,
    opts: &SynthOptions,
    rng: &mut Pcg32,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut files = 0;
    let splits = [
        (Split::Train, opts.frames),
        (Split::Val, opts.test_views),
        (Split::Test, opts.test_views),
    ];
    for (split, views) in splits {
        let mut writer = DnerfWriter::new(out, split, FOV_X);
        for i in 0..views {
            let (time, azimuth) = if split == Split::Train {
                (time_of(i, views), golden * i as f64)
            } else {
                (rng.next_f64(), rng.range_f64(0.0, std::f64::consts::TAU))
            };
            let camera = orbit_camera(azimuth, rng.range_f64(0.15, 0.8), opts);
            progress(&format!("{} view {}/{views}", split.name(), i + 1));
            let frame = render(scene, time, &camera);
            writer.add(time, &camera, frame.picture())?;
        }
        files += writer.finish()?;
    }
    Ok(files)
}

/// Cameras of a rig with their ids.
type Rig = Vec<(u32, Camera)>;

/// The multi-view rig: a ring of training cameras at varied heights (ids
/// 0..cameras) and test cameras between them (the ids after).
fn ring(opts: &SynthOptions, rng: &mut Pcg32) -> (Rig, Rig) {
    let n = opts.cameras;
    let ring = |i: f64, rng: &mut Pcg32| {
        orbit_camera(
            std::f64::consts::TAU * i / n as f64,
            rng.range_f64(0.05, 0.7),
            opts,
        )
    };
    let train: Vec<(u32, Camera)> = (0..n).map(|i| (i, ring(i as f64, rng))).collect();
    let test: Vec<(u32, Camera)> = (0..opts.test_views)
        .map(|j| {
            (
                n + j,
                ring(
                    (j as f64 + 0.5) * n as f64 / opts.test_views.max(1) as f64,
                    rng,
                ),
            )
        })
        .collect();
    (train, test)
}

fn write_panoptic(
    out: &Path,
    scene: &Scene,
    opts: &SynthOptions,
    rng: &mut Pcg32,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let (train, test) = ring(opts, rng);
    let mut files = 0;
    for (split, cams) in [(Split::Train, &train), (Split::Test, &test)] {
        let mut writer = PanopticWriter::new(out, split, (opts.width, opts.height));
        for f in 0..opts.frames {
            let time = time_of(f, opts.frames);
            for (id, cam) in cams.iter() {
                progress(&format!(
                    "{}_meta.json: frame {}/{}, camera {id}",
                    split.name(),
                    f + 1,
                    opts.frames
                ));
                let frame = render(scene, time, cam);
                writer.add(f as usize, *id, cam, frame.picture())?;
            }
        }
        files += writer.finish()?;
    }
    let cloud = initial_point_cloud(scene, opts, rng);
    crate::data::write_panoptic_cloud(out, &cloud)?;
    Ok(files + 1)
}

/// The lens `synth` gives the layouts that carry distortion: mild barrel
/// distortion with some decentring, as a phone camera's calibration reads.
pub const LENS_DISTORTION: Distortion = Distortion::RadialTangential {
    k: [-0.05, 0.01, 0.0],
    p: [5e-4, -5e-4],
};

/// `camera`'s intrinsics with `LENS_DISTORTION`, or none (`pinhole`).
fn lens_of(camera: &Camera, opts: &SynthOptions) -> Lens {
    let distortion = match opts.pinhole {
        true => Distortion::RadialTangential {
            k: [0.0; 3],
            p: [0.0; 2],
        },
        false => LENS_DISTORTION,
    };
    Lens {
        fx: camera.fx,
        fy: camera.fy,
        cx: camera.cx,
        cy: camera.cy,
        distortion,
    }
}

/// One view of a rig export: where its image and mask went, its camera and
/// lens; `gt/cameras.json` lists them so tests compare what a loader reads.
struct Written {
    image: String,
    time: f64,
    camera: Camera,
    lens: Option<Lens>,
}

fn write_camera_truth(out: &Path, written: &[Written]) -> Result<(), SynthError> {
    let entries: Vec<String> = written
        .iter()
        .map(|w| {
            // A lens without distortion is read as none (a pinhole).
            let lens = match w.lens.as_ref().filter(|l| l.distortion.nonzero().is_some()) {
                None => "null".to_string(),
                Some(l) => {
                    let Distortion::RadialTangential { k, p } = l.distortion else {
                        unreachable!("synth writes radial-tangential lenses")
                    };
                    format!(
                        "{{\"fx\": {}, \"fy\": {}, \"cx\": {}, \"cy\": {}, \"k\": [{}, {}, {}], \"p\": [{}, {}]}}",
                        l.fx, l.fy, l.cx, l.cy, k[0], k[1], k[2], p[0], p[1]
                    )
                }
            };
            format!(
                "{{\"image\": \"{}\", \"time\": {}, \"lens\": {lens}, \"camera\": {}}}",
                w.image,
                w.time,
                crate::data::camera_json(&w.camera).trim()
            )
        })
        .collect();
    let json = format!("{{\"views\": [\n{}\n]}}\n", entries.join(",\n"));
    Ok(write_file(&out.join("gt/cameras.json"), json.as_bytes())?)
}

/// The ring as nerfstudio data (see `Format::Nerfstudio`).
fn write_nerfstudio(
    out: &Path,
    scene: &Scene,
    opts: &SynthOptions,
    rng: &mut Pcg32,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let (train, test) = ring(opts, rng);
    let mut writer = NerfstudioWriter::new(out);
    let mut written = Vec::new();
    for f in 0..opts.frames {
        let time = time_of(f, opts.frames);
        for (id, cam) in train.iter().chain(&test) {
            progress(&format!("frame {}/{}, camera {id}", f + 1, opts.frames));
            let lens = lens_of(cam, opts);
            let frame = render_through(scene, time, cam, Some(&lens));
            let is_test = *id >= opts.cameras;
            let image = writer.add(f as usize, *id, is_test, time, cam, &lens, frame.picture())?;
            written.push(Written {
                image,
                time,
                camera: cam.clone(),
                lens: Some(lens),
            });
        }
    }
    let files = writer.finish(&initial_point_cloud(scene, opts, rng))?;
    write_camera_truth(out, &written)?;
    Ok(files + 1)
}

/// The scene.json of synthetic HyperNeRF exports: the files' positions
/// and points are p / scale + center, so that HyperNeRF's (p - center) x
/// scale gives the scene's coordinates back.
const HYPERNERF_SCALE: f64 = 0.5;
const HYPERNERF_CENTER: [f64; 3] = [0.3, -0.2, 0.1];

/// One moving camera as HyperNeRF (see `Format::HyperNerf`).
fn write_hypernerf(
    out: &Path,
    scene: &Scene,
    opts: &SynthOptions,
    rng: &mut Pcg32,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let near_far = [
        0.5 * RIG_RADIUS * HYPERNERF_SCALE,
        2.0 * RIG_RADIUS * HYPERNERF_SCALE,
    ];
    let mut writer = HyperNerfWriter::new(out, HYPERNERF_SCALE, HYPERNERF_CENTER, near_far);
    let mut written = Vec::new();
    let views = (0..opts.frames)
        .map(|i| (true, i))
        .chain((0..opts.test_views).map(|j| (false, j)));
    for (train, i) in views {
        let (id, step, azimuth) = if train {
            (format!("t_{i:04}"), i, golden * i as f64)
        } else {
            let step = rng.below(opts.frames);
            (
                format!("v_{i:04}"),
                step,
                rng.range_f64(0.0, std::f64::consts::TAU),
            )
        };
        let time = time_of(step, opts.frames);
        let cam = orbit_camera(azimuth, rng.range_f64(0.15, 0.8), opts);
        progress(&format!("view {id}"));
        let lens = lens_of(&cam, opts);
        let frame = render_through(scene, time, &cam, Some(&lens));
        let image = writer.add(&id, step, train, &cam, &lens, frame.picture())?;
        written.push(Written {
            image,
            time,
            camera: cam,
            lens: Some(lens),
        });
    }
    let files = writer.finish(&initial_point_cloud(scene, opts, rng))?;
    write_camera_truth(out, &written)?;
    Ok(files + 1)
}

/// The ring as N3DV (see `Format::N3dv`).
fn write_n3dv(
    out: &Path,
    scene: &Scene,
    opts: &SynthOptions,
    rng: &mut Pcg32,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let (train, test) = ring(opts, rng);
    // cam00 is the held-out camera.
    let cameras: Vec<&Camera> = test.iter().take(1).chain(&train).map(|(_, c)| c).collect();
    let mut writer = N3dvWriter::new(out, [0.5 * RIG_RADIUS, 2.0 * RIG_RADIUS]);
    let mut written = Vec::new();
    for (n, cam) in cameras.iter().enumerate() {
        for f in 0..opts.frames {
            progress(&format!(
                "camera {}/{}, frame {}",
                n + 1,
                cameras.len(),
                f + 1
            ));
            let time = time_of(f, opts.frames);
            let image = writer.add_frame(f as usize, render(scene, time, cam).picture())?;
            written.push(Written {
                image,
                time,
                camera: (*cam).clone(),
                lens: None,
            });
        }
        writer.finish_camera(cam)?;
    }
    let files = writer.finish()?;
    write_camera_truth(out, &written)?;
    Ok(files + 1)
}

/// The ring's training cameras as a COLMAP model (see `Format::Colmap`).
fn write_colmap(
    out: &Path,
    scene: &Scene,
    opts: &SynthOptions,
    text: bool,
    rng: &mut Pcg32,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let (train, _) = ring(opts, rng);
    let mut writer = ColmapWriter::new(out, text);
    let mut written = Vec::new();
    for f in 0..opts.frames {
        let time = time_of(f, opts.frames);
        for (id, cam) in &train {
            progress(&format!("frame {}/{}, camera {id}", f + 1, opts.frames));
            let lens = lens_of(cam, opts);
            let frame = render_through(scene, time, cam, Some(&lens));
            let image = writer.add(f as usize, *id, cam, &lens, frame.picture())?;
            written.push(Written {
                image,
                time,
                camera: cam.clone(),
                lens: Some(lens),
            });
        }
    }
    let files = writer.finish(&initial_point_cloud(scene, opts, rng))?;
    write_camera_truth(out, &written)?;
    Ok(files + 1)
}

/// The layouts' initial point cloud: surface samples at t = 0 with their
/// texture colour (x y z r g b).
fn initial_point_cloud(scene: &Scene, opts: &SynthOptions, rng: &mut Pcg32) -> Vec<[f32; 6]> {
    let mut data = Vec::new();
    let per_object = (opts.gt_points / scene.objects.len().max(1)).max(1);
    let visible: Vec<_> = scene.objects.iter().filter(|o| o.visible(0.0)).collect();
    for (i, object) in visible.iter().enumerate() {
        let pose = object.pose(0.0);
        for (p, _) in object.surface_samples(0.0, per_object / 4, rng) {
            if inside_another(&visible, i, 0.0, p) {
                continue;
            }
            let c = object.albedo(pose.to_local(p));
            data.push([p.x, p.y, p.z, c.x, c.y, c.z].map(|v| v as f32));
        }
    }
    data
}

/// Whether `p` (on object `own`'s surface) lies inside another object: such
/// points are hidden inside the union (a limb's end in a torso) and are not
/// part of the scene's surface.
fn inside_another(objects: &[&Object], own: usize, t: f64, p: DVec3) -> bool {
    objects
        .iter()
        .enumerate()
        .any(|(j, o)| j != own && o.world_sdf(&o.pose(t), p) < -1e-9)
}

fn write_ground_truth(
    out: &Path,
    scene: &Scene,
    opts: &SynthOptions,
    rng: &mut Pcg32,
    progress: &mut dyn FnMut(&str),
) -> Result<usize, SynthError> {
    let mut index = String::from("{\"frames\": [\n");
    for f in 0..opts.frames {
        let time = time_of(f, opts.frames);
        progress(&format!("ground truth {}/{}", f + 1, opts.frames));
        let visible: Vec<_> = scene.objects.iter().filter(|o| o.visible(time)).collect();
        let total_area: f64 = visible.iter().map(|o| o.shape.area()).sum();
        let mut points = Vec::new();
        for (i, o) in visible.iter().enumerate() {
            let count = (opts.gt_points as f64 * o.shape.area() / total_area).round() as usize;
            let samples = o.surface_samples(time, count, rng);
            points.extend(
                samples
                    .into_iter()
                    .filter(|(p, _)| !inside_another(&visible, i, time, *p)),
            );
        }
        let name = format!("gt/frame_{f:06}.ply");
        let f32s = |v: DVec3| v.as_vec3().to_array();
        let positions: Vec<[f32; 3]> = points.iter().map(|(p, _)| f32s(*p)).collect();
        let normals: Vec<[f32; 3]> = points.iter().map(|(_, n)| f32s(*n)).collect();
        let vertices = Vertices {
            positions: &positions,
            normals: Some(&normals),
            colours: None,
        };
        ply::write_points(&out.join(&name), &vertices)?;
        let sep = if f + 1 < opts.frames { "," } else { "" };
        writeln!(
            index,
            "  {{\"frame\": {f}, \"time\": {time}, \"points\": \"{name}\"}}{sep}"
        )
        .unwrap();
    }
    index += "]}\n";
    write_file(&out.join("gt/frames.json"), index.as_bytes())?;
    Ok(opts.frames as usize + 1)
}
