//! COLMAP sparse models (COLMAP 3.x/4.x `cameras`, `images`, `points3D`,
//! binary or text; rig and frame files are not needed) over synchronised
//! video: `images/<camera>/<frame>.<ext>`. The model holds one image per
//! camera (a fixed rig: its pose serves every frame in the folder) or one per
//! camera and frame. Frames with the same name are one moment; times spread
//! the sorted frame names over [0, 1]. Images without a folder are one
//! moving camera, in name order. Masks: `masks/<name>.png` (COLMAP's
//! convention) or `masks/<name>` with a .png extension. `points3D` is the
//! point cloud. Cameras are OpenCV, pixel centres at (i + 0.5, j + 0.5).
//! Read by `load_colmap`, written (a fixed rig) by `ColmapWriter`.
use super::lens::{pinhole_for, Distortion, Lens};
use super::{check_camera, write_picture, DataError, Picture, Split, Stored, View};
use crate::camera::Camera;
use crate::fsutil::{sorted_names, FileError};
use crate::render::to_u8;
use glam::{DMat3, DMat4, DQuat, DVec3};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The folders a model is looked for in, in order.
pub const MODEL_DIRS: [&str; 2] = ["sparse/0", "sparse"];

/// The model's folder under `dir`, if it has one.
pub fn model_dir(dir: &Path) -> Option<PathBuf> {
    MODEL_DIRS
        .iter()
        .map(|m| dir.join(m))
        .find(|m| m.join("cameras.bin").is_file() || m.join("cameras.txt").is_file())
}

struct ColmapCamera {
    width: u32,
    height: u32,
    intrinsics: [f64; 4],
    distortion: Option<Distortion>,
}

struct ColmapImage {
    camera_id: u32,
    world_to_camera: DMat4,
    name: String,
}

/// (model id, name, parameter count) of the models COLMAP numbers 0..=17.
const MODELS: [(&str, usize); 18] = [
    ("SIMPLE_PINHOLE", 3),
    ("PINHOLE", 4),
    ("SIMPLE_RADIAL", 4),
    ("RADIAL", 5),
    ("OPENCV", 8),
    ("OPENCV_FISHEYE", 8),
    ("FULL_OPENCV", 12),
    ("FOV", 5),
    ("SIMPLE_RADIAL_FISHEYE", 4),
    ("RADIAL_FISHEYE", 5),
    ("THIN_PRISM_FISHEYE", 12),
    ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
    ("SIMPLE_DIVISION", 4),
    ("DIVISION", 5),
    ("SIMPLE_FISHEYE", 3),
    ("FISHEYE", 4),
    ("EUCM", 6),
    ("EQUIRECTANGULAR", 2),
];

/// A camera from its model name and parameters; `bad` words the error.
fn camera_of(
    model: &str,
    width: u32,
    height: u32,
    p: &[f64],
    bad: &dyn Fn(String) -> DataError,
) -> Result<ColmapCamera, DataError> {
    let rt = |k: [f64; 3], p: [f64; 2]| Some(Distortion::RadialTangential { k, p });
    let (intrinsics, distortion) = match (model, p.len()) {
        ("SIMPLE_PINHOLE", 3) => ([p[0], p[0], p[1], p[2]], None),
        ("PINHOLE", 4) => ([p[0], p[1], p[2], p[3]], None),
        ("SIMPLE_RADIAL", 4) => ([p[0], p[0], p[1], p[2]], rt([p[3], 0.0, 0.0], [0.0; 2])),
        ("RADIAL", 5) => ([p[0], p[0], p[1], p[2]], rt([p[3], p[4], 0.0], [0.0; 2])),
        ("OPENCV", 8) => ([p[0], p[1], p[2], p[3]], rt([p[4], p[5], 0.0], [p[6], p[7]])),
        ("OPENCV_FISHEYE", 8) => (
            [p[0], p[1], p[2], p[3]],
            Some(Distortion::Fisheye {
                k: [p[4], p[5], p[6], p[7]],
            }),
        ),
        // k4..k6 (the rational terms) must be zero.
        ("FULL_OPENCV", 12) if p[9..].iter().all(|&k| k == 0.0) => {
            ([p[0], p[1], p[2], p[3]], rt([p[4], p[5], p[8]], [p[6], p[7]]))
        }
        _ => return Err(bad(format!(
            "camera model {model} with {} parameters is not supported (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, OPENCV_FISHEYE, FULL_OPENCV without k4..k6)",
            p.len()
        ))),
    };
    if p.iter().any(|v| !v.is_finite()) {
        return Err(bad(format!("camera parameters {p:?} are not finite")));
    }
    Ok(ColmapCamera {
        width,
        height,
        intrinsics,
        distortion,
    })
}

/// A world-to-camera matrix from COLMAP's (qw, qx, qy, qz) and t.
fn pose(q: [f64; 4], t: [f64; 3]) -> Option<DMat4> {
    let quat = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
    let norm = quat.length();
    if !norm.is_finite() || norm < 1e-9 || t.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let r = DMat3::from_quat(quat / norm);
    Some(DMat4::from_cols(
        r.x_axis.extend(0.0),
        r.y_axis.extend(0.0),
        r.z_axis.extend(0.0),
        DVec3::from(t).extend(1.0),
    ))
}

/// Little-endian reads from a binary model file, failing with its path.
struct Binary<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl Binary<'_> {
    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], DataError> {
        let b = self
            .bytes
            .get(self.at..self.at + N)
            .ok_or_else(|| DataError::Invalid {
                path: self.path.into(),
                problem: format!("truncated at byte {} ({what})", self.at),
            })?;
        self.at += N;
        Ok(b.try_into().unwrap())
    }
    fn u32(&mut self, what: &str) -> Result<u32, DataError> {
        Ok(u32::from_le_bytes(self.take(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64, DataError> {
        Ok(u64::from_le_bytes(self.take(what)?))
    }
    fn f64(&mut self, what: &str) -> Result<f64, DataError> {
        Ok(f64::from_le_bytes(self.take(what)?))
    }
    fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], DataError> {
        let mut v = [0.0; N];
        for x in &mut v {
            *x = self.f64(what)?;
        }
        Ok(v)
    }
    /// A count of records of at least `min_size` bytes each, checked
    /// against what is left of the file before anything is allocated.
    fn count(&mut self, what: &str, min_size: usize) -> Result<usize, DataError> {
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.at) as u64;
        if n.saturating_mul(min_size as u64) > left {
            return Err(DataError::Invalid {
                path: self.path.into(),
                problem: format!(
                    "{n} {what} declared, the file holds at most {}",
                    left / min_size as u64
                ),
            });
        }
        Ok(n as usize)
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, DataError> {
    Ok(std::fs::read(path).map_err(FileError::at(path))?)
}

fn invalid(path: &Path) -> impl Fn(String) -> DataError + '_ {
    move |problem| DataError::Invalid {
        path: path.into(),
        problem,
    }
}

fn cameras_bin(path: &Path) -> Result<BTreeMap<u32, ColmapCamera>, DataError> {
    let bytes = read_bytes(path)?;
    let mut b = Binary {
        bytes: &bytes,
        at: 0,
        path,
    };
    let mut cameras = BTreeMap::new();
    for _ in 0..b.count("cameras", 24)? {
        let id = b.u32("camera_id")?;
        let model = b.u32("model_id")? as usize;
        let (w, h) = (b.u64("width")?, b.u64("height")?);
        let bad = |p: String| invalid(path)(format!("camera {id}: {p}"));
        let &(name, count) = MODELS
            .get(model)
            .ok_or_else(|| bad(format!("unknown camera model id {model}")))?;
        let params: Vec<f64> = (0..count)
            .map(|_| b.f64("params"))
            .collect::<Result<_, _>>()?;
        let size = |v: u64| u32::try_from(v).map_err(|_| bad(format!("image size {w}x{h}")));
        cameras.insert(id, camera_of(name, size(w)?, size(h)?, &params, &bad)?);
    }
    Ok(cameras)
}

fn images_bin(path: &Path) -> Result<Vec<ColmapImage>, DataError> {
    let bytes = read_bytes(path)?;
    let mut b = Binary {
        bytes: &bytes,
        at: 0,
        path,
    };
    let mut images = Vec::new();
    for _ in 0..b.count("images", 73)? {
        let id = b.u32("image_id")?;
        let (q, t) = (b.f64s::<4>("qvec")?, b.f64s::<3>("tvec")?);
        let camera_id = b.u32("camera_id")?;
        let end = bytes[b.at..]
            .iter()
            .position(|&c| c == 0)
            .ok_or_else(|| invalid(path)(format!("image {id}: the name is not terminated")))?;
        let name = String::from_utf8_lossy(&bytes[b.at..b.at + end]).into_owned();
        b.at += end + 1;
        let points = b.count("points2D", 24)?;
        b.at += 24 * points;
        let world_to_camera = pose(q, t).ok_or_else(|| {
            invalid(path)(format!(
                "image {id} ({name}): the pose is not a finite rotation and translation"
            ))
        })?;
        images.push(ColmapImage {
            camera_id,
            world_to_camera,
            name,
        });
    }
    Ok(images)
}

fn points_bin(path: &Path) -> Result<Vec<[f32; 6]>, DataError> {
    let bytes = read_bytes(path)?;
    let mut b = Binary {
        bytes: &bytes,
        at: 0,
        path,
    };
    let mut points = Vec::new();
    for _ in 0..b.count("points", 51)? {
        b.u64("point3D_id")?;
        let xyz = b.f64s::<3>("xyz")?;
        let rgb = b.take::<3>("rgb")?;
        b.f64("error")?;
        let track = b.count("track elements", 8)?;
        b.at += 8 * track;
        points.push(coloured(xyz, rgb.map(|c| c as f64)));
    }
    Ok(points)
}

fn coloured(xyz: [f64; 3], rgb: [f64; 3]) -> [f32; 6] {
    [
        xyz[0],
        xyz[1],
        xyz[2],
        rgb[0] / 255.0,
        rgb[1] / 255.0,
        rgb[2] / 255.0,
    ]
    .map(|v| v as f32)
}

/// The lines of a text model that are not comments, numbered from 1.
fn text_lines(path: &Path) -> Result<Vec<(usize, String)>, DataError> {
    let text =
        String::from_utf8(read_bytes(path)?).map_err(|_| invalid(path)("not UTF-8 text".into()))?;
    Ok(text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#'))
        .map(|(i, l)| (i + 1, l.trim().to_string()))
        .collect())
}

/// The whitespace-separated numbers of `fields`, or an error naming the line.
fn numbers(fields: &[&str], path: &Path, line: usize) -> Result<Vec<f64>, DataError> {
    fields
        .iter()
        .map(|f| f.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            invalid(path)(format!(
                "line {line}: {:?} are not finite numbers",
                fields.join(" ")
            ))
        })
}

fn cameras_txt(path: &Path) -> Result<BTreeMap<u32, ColmapCamera>, DataError> {
    let mut cameras = BTreeMap::new();
    for (line, text) in text_lines(path)?.into_iter().filter(|(_, t)| !t.is_empty()) {
        let f: Vec<&str> = text.split_whitespace().collect();
        let bad = |p: String| invalid(path)(format!("line {line}: {p}"));
        if f.len() < 4 {
            return Err(bad("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]".into()));
        }
        let id: u32 = f[0]
            .parse()
            .map_err(|_| bad(format!("camera id {:?}", f[0])))?;
        let size = |s: &str| {
            s.parse::<u32>()
                .map_err(|_| bad(format!("image size {s:?}")))
        };
        let params = numbers(&f[4..], path, line)?;
        let bad = |p: String| invalid(path)(format!("line {line}: camera {id}: {p}"));
        cameras.insert(
            id,
            camera_of(f[1], size(f[2])?, size(f[3])?, &params, &bad)?,
        );
    }
    Ok(cameras)
}

fn images_txt(path: &Path) -> Result<Vec<ColmapImage>, DataError> {
    let lines = text_lines(path)?;
    let mut images = Vec::new();
    let mut rows = lines.iter();
    // Two lines an image; the second (its 2D points) may be empty, but
    // COLMAP always writes it, so a file without them is refused rather than
    // read as every other image.
    while let Some((line, text)) = rows.next() {
        if text.is_empty() {
            continue;
        }
        let bad = |p: String| invalid(path)(format!("line {line}: {p}"));
        if let Some((points_line, points)) = rows.next() {
            if !is_points_line(points) {
                return Err(invalid(path)(format!(
                    "line {points_line}: expected the 2D points of the image on line {line} (X Y POINT3D_ID, repeated, or empty); COLMAP writes such a line after every image"
                )));
            }
        }
        let f: Vec<&str> = text.split_whitespace().collect();
        if f.len() < 10 {
            return Err(bad(
                "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME".into()
            ));
        }
        let v = numbers(&f[1..8], path, *line)?;
        let camera_id = f[8]
            .parse()
            .map_err(|_| bad(format!("camera id {:?}", f[8])))?;
        let world_to_camera = pose([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
            .ok_or_else(|| bad("the pose is not a rotation and translation".into()))?;
        images.push(ColmapImage {
            camera_id,
            world_to_camera,
            name: f[9..].join(" "),
        });
    }
    Ok(images)
}

/// Whether `text` has the shape of an image's 2D points: (X Y POINT3D_ID)
/// triples of numbers, or nothing.
fn is_points_line(text: &str) -> bool {
    let fields: Vec<&str> = text.split_whitespace().collect();
    fields.len().is_multiple_of(3) && fields.iter().all(|f| f.parse::<f64>().is_ok())
}

fn points_txt(path: &Path) -> Result<Vec<[f32; 6]>, DataError> {
    let mut points = Vec::new();
    for (line, text) in text_lines(path)?.into_iter().filter(|(_, t)| !t.is_empty()) {
        let f: Vec<&str> = text.split_whitespace().collect();
        if f.len() < 8 {
            return Err(invalid(path)(format!(
                "line {line}: expected POINT3D_ID X Y Z R G B ERROR TRACK[]"
            )));
        }
        let v = numbers(&f[1..7], path, line)?;
        points.push(coloured([v[0], v[1], v[2]], [v[3], v[4], v[5]]));
    }
    Ok(points)
}

/// The model's file `name`.bin, else `name`.txt.
fn model_file(model: &Path, name: &str) -> Result<(PathBuf, bool), DataError> {
    let bin = model.join(format!("{name}.bin"));
    if bin.is_file() {
        return Ok((bin, true));
    }
    let txt = model.join(format!("{name}.txt"));
    if txt.is_file() {
        return Ok((txt, false));
    }
    Err(FileError {
        path: bin,
        source: std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("no {name}.bin or {name}.txt"),
        ),
    }
    .into())
}

/// The model's point cloud (xyz, rgb in [0, 1]).
pub fn colmap_cloud(dir: &Path) -> Result<Option<Vec<[f32; 6]>>, DataError> {
    let Some(model) = model_dir(dir) else {
        return Ok(None);
    };
    match model_file(&model, "points3D") {
        Err(_) => Ok(None),
        Ok((path, true)) => points_bin(&path).map(Some),
        Ok((path, false)) => points_txt(&path).map(Some),
    }
}

const IMAGE_EXTENSIONS: [&str; 4] = ["png", "jpg", "jpeg", "bmp"];

/// The image files of `folder`, sorted by name.
fn frames_in(folder: &Path) -> Result<Vec<String>, DataError> {
    Ok(sorted_names(folder, |n| {
        Path::new(n).extension().is_some_and(|e| {
            IMAGE_EXTENSIONS.contains(&e.to_string_lossy().to_lowercase().as_str())
        })
    })?)
}

/// The mask of image `name` (relative to images/), if there is one.
fn mask_of(dir: &Path, name: &str) -> Option<PathBuf> {
    let masks = dir.join("masks");
    [
        masks.join(format!("{name}.png")),
        masks.join(Path::new(name).with_extension("png")),
    ]
    .into_iter()
    .find(|m| m.is_file())
}

/// What the model says: its cameras, its images by name.
struct Model {
    cameras: BTreeMap<u32, ColmapCamera>,
    images: Vec<ColmapImage>,
    images_path: PathBuf,
}

fn read_model(dir: &Path) -> Result<Model, DataError> {
    let model = model_dir(dir)
        .ok_or_else(|| invalid(dir)("no COLMAP model (sparse/0/cameras.bin or .txt)".into()))?;
    let cameras = match model_file(&model, "cameras")? {
        (path, true) => cameras_bin(&path)?,
        (path, false) => cameras_txt(&path)?,
    };
    let (images_path, binary) = model_file(&model, "images")?;
    let images = if binary {
        images_bin(&images_path)?
    } else {
        images_txt(&images_path)?
    };
    if images.is_empty() {
        return Err(invalid(&images_path)("no images".into()));
    }
    Ok(Model {
        cameras,
        images,
        images_path,
    })
}

/// The time the model's images show when the model holds one image per
/// camera, all of the same frame (the rig's pose taken at that moment):
/// where its point cloud belongs. None: it spans the video.
pub fn colmap_cloud_time(dir: &Path) -> Result<Option<f64>, DataError> {
    let views = load_colmap(dir, Split::Train)?;
    let model = read_model(dir)?;
    let names: BTreeSet<&str> = model.images.iter().map(|i| i.name.as_str()).collect();
    let times: BTreeSet<u64> = views
        .iter()
        .filter(|v| {
            let rel = v.image.strip_prefix(dir.join("images")).unwrap_or(&v.image);
            names.contains(rel.to_string_lossy().as_ref())
        })
        .map(|v| v.time.to_bits())
        .collect();
    let fixed_rig = model.images.len() < views.len();
    Ok((fixed_rig && times.len() == 1).then(|| f64::from_bits(*times.first().unwrap())))
}

/// One view to load: (camera folder, frame file name, the posing image).
type Shot<'a> = (String, String, &'a ColmapImage);

/// Every frame of each camera's folder, posed by its own image or, in a
/// fixed rig (one image for the camera), by that one; the camera folders;
/// whether the images are a rig (each in a camera folder).
fn shots<'a>(
    model: &'a Model,
    images_dir: &Path,
) -> Result<(Vec<Shot<'a>>, Vec<String>, bool), DataError> {
    // (camera folder, frame name) -> model image.
    let mut posed: BTreeMap<(String, String), &ColmapImage> = BTreeMap::new();
    for image in &model.images {
        let (folder, frame) = match image.name.rsplit_once('/') {
            Some((f, n)) => (f.to_string(), n.to_string()),
            None => (String::new(), image.name.clone()),
        };
        posed.insert((folder, frame), image);
    }
    let folders: BTreeSet<&String> = posed.keys().map(|(f, _)| f).collect();
    let rig = !folders.contains(&String::new());
    // Every frame of each camera's folder, posed by its own image or, with
    // one image for the camera, by that one.
    let mut shots: Vec<Shot> = Vec::new();
    for folder in &folders {
        let own: Vec<(&String, &&ColmapImage)> = posed
            .iter()
            .filter(|((f, _), _)| f == *folder)
            .map(|((_, n), i)| (n, i))
            .collect();
        if rig && own.len() == 1 {
            for frame in frames_in(&images_dir.join(folder))? {
                shots.push((folder.to_string(), frame, own[0].1));
            }
        } else {
            shots.extend(
                own.into_iter()
                    .map(|(n, i)| (folder.to_string(), n.clone(), *i)),
            );
        }
    }
    Ok((shots, folders.into_iter().cloned().collect(), rig))
}

pub fn load_colmap(dir: &Path, split: Split) -> Result<Vec<View>, DataError> {
    if split != Split::Train {
        return Ok(Vec::new());
    }
    let model = read_model(dir)?;
    let images_dir = dir.join("images");
    let (shots, folders, rig) = shots(&model, &images_dir)?;
    // A rig's moments are frame names; one moving camera's are its images.
    let moments: BTreeSet<String> = shots
        .iter()
        .map(|(f, n, _)| if rig { stem(n) } else { format!("{f}/{n}") })
        .collect();
    let moments: Vec<String> = moments.into_iter().collect();
    let last = (moments.len().max(2) - 1) as f64;
    let mut views = Vec::with_capacity(shots.len());
    for (index, (folder, frame, image)) in shots.iter().enumerate() {
        let camera = model.cameras.get(&image.camera_id).ok_or_else(|| {
            invalid(&model.images_path)(format!(
                "image {:?}: camera {} is not in the cameras file",
                image.name, image.camera_id
            ))
        })?;
        let name = if folder.is_empty() {
            frame.clone()
        } else {
            format!("{folder}/{frame}")
        };
        let moment = if rig {
            stem(frame)
        } else {
            format!("{folder}/{frame}")
        };
        let time = moments.binary_search(&moment).unwrap() as f64 / last;
        let (pinhole, lens) = pinhole_for(
            camera.width,
            camera.height,
            camera.intrinsics,
            camera.distortion,
            image.world_to_camera,
        );
        check_camera(
            &pinhole,
            &model.images_path,
            &format!("image {:?}", image.name),
        )?;
        views.push(View {
            camera: pinhole,
            time,
            image: images_dir.join(&name),
            mask: mask_of(dir, &name),
            camera_id: if rig {
                folders.iter().position(|f| f == folder).unwrap()
            } else {
                index
            },
            file_size: (camera.width, camera.height),
            lens,
        });
    }
    Ok(views)
}

/// A frame name without its extension: the moment it shows.
fn stem(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned())
}

/// Writes a fixed rig as `load_colmap` reads it: each view's JPEG
/// (`images/cam<id>/<frame>.jpg`) and mask (`masks/<name>.png`) as it is
/// added, then the model under sparse/0, binary or text: camera i + 1 (an
/// OPENCV lens) and image i + 1 (its frame 0) for the i-th camera added,
/// and the point cloud with empty tracks.
pub struct ColmapWriter {
    dir: PathBuf,
    text: bool,
    /// The rig's cameras in the order first added: id, pose, OPENCV parameters.
    rig: Vec<(u32, Camera, [f64; 8])>,
    images: usize,
}

impl ColmapWriter {
    /// `text`: the model in COLMAP's text format, else binary.
    pub fn new(dir: &Path, text: bool) -> Self {
        Self {
            dir: dir.into(),
            text,
            rig: Vec::new(),
            images: 0,
        }
    }

    /// The image of rig camera `id` at frame index `frame`, seen through
    /// `lens`; its path in the dataset.
    pub fn add(
        &mut self,
        frame: usize,
        id: u32,
        camera: &Camera,
        lens: &Lens,
        image: Picture,
    ) -> Result<String, DataError> {
        let params = lens.opencv().ok_or_else(|| DataError::Invalid {
            path: self.dir.join(MODEL_DIRS[0]),
            problem: "the OPENCV camera model cannot hold this lens".into(),
        })?;
        if !self.rig.iter().any(|(known, _, _)| *known == id) {
            self.rig.push((id, camera.clone(), params));
        }
        let name = format!("cam{id:02}/{frame:05}.jpg");
        write_picture(&self.dir.join("images").join(&name), image, Stored::Jpeg)?;
        let mask = self.dir.join(format!("masks/{name}.png"));
        write_picture(&mask, image, Stored::MaskPng)?;
        self.images += 1;
        Ok(format!("images/{name}"))
    }

    /// Writes the model with `cloud` (x y z r g b, colours in [0, 1]) as its
    /// points; the files written.
    pub fn finish(self, cloud: &[[f32; 6]]) -> Result<usize, DataError> {
        let files: [(&str, Vec<u8>); 3] = if self.text {
            [
                ("cameras.txt", self.cameras_txt().into_bytes()),
                ("images.txt", self.images_txt().into_bytes()),
                ("points3D.txt", points_txt_of(cloud).into_bytes()),
            ]
        } else {
            [
                ("cameras.bin", self.cameras_bin()),
                ("images.bin", self.images_bin()),
                ("points3D.bin", points_bin_of(cloud)),
            ]
        };
        let model = self.dir.join(MODEL_DIRS[0]);
        for (name, bytes) in &files {
            crate::fsutil::write_file(&model.join(name), bytes)?;
        }
        Ok(2 * self.images + files.len())
    }

    /// (qw, qx, qy, qz, tx, ty, tz) of the world-to-camera pose.
    fn pose(c: &Camera) -> [f64; 7] {
        let m = c.world_to_camera;
        let q = DQuat::from_mat3(&DMat3::from_mat4(m));
        let t = m.w_axis;
        [q.w, q.x, q.y, q.z, t.x, t.y, t.z]
    }

    fn cameras_txt(&self) -> String {
        let mut s = String::from("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n");
        for (i, (_, c, params)) in self.rig.iter().enumerate() {
            let p: Vec<String> = params.iter().map(|v| v.to_string()).collect();
            let (w, h) = (c.width, c.height);
            s += &format!("{} OPENCV {w} {h} {}\n", i + 1, p.join(" "));
        }
        s
    }

    /// Each image's line and its empty POINTS2D line.
    fn images_txt(&self) -> String {
        let mut s = String::from("# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n");
        for (i, (id, c, _)) in self.rig.iter().enumerate() {
            let q: Vec<String> = Self::pose(c).iter().map(|v| v.to_string()).collect();
            s += &format!(
                "{} {} {} cam{id:02}/00000.jpg\n\n",
                i + 1,
                q.join(" "),
                i + 1
            );
        }
        s
    }

    fn cameras_bin(&self) -> Vec<u8> {
        let mut b = (self.rig.len() as u64).to_le_bytes().to_vec();
        for (i, (_, c, params)) in self.rig.iter().enumerate() {
            b.extend((i as u32 + 1).to_le_bytes());
            // OPENCV's model id.
            b.extend(4i32.to_le_bytes());
            b.extend((c.width as u64).to_le_bytes());
            b.extend((c.height as u64).to_le_bytes());
            params.iter().for_each(|v| b.extend(v.to_le_bytes()));
        }
        b
    }

    fn images_bin(&self) -> Vec<u8> {
        let mut b = (self.rig.len() as u64).to_le_bytes().to_vec();
        for (i, (id, c, _)) in self.rig.iter().enumerate() {
            b.extend((i as u32 + 1).to_le_bytes());
            Self::pose(c).iter().for_each(|v| b.extend(v.to_le_bytes()));
            b.extend((i as u32 + 1).to_le_bytes());
            b.extend(format!("cam{id:02}/00000.jpg\0").bytes());
            // No 2D points.
            b.extend(0u64.to_le_bytes());
        }
        b
    }
}

fn points_txt_of(cloud: &[[f32; 6]]) -> String {
    let mut s = String::from("# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n");
    for (i, p) in cloud.iter().enumerate() {
        let [r, g, b] = [p[3], p[4], p[5]].map(to_u8);
        s += &format!("{} {} {} {} {r} {g} {b} 0\n", i + 1, p[0], p[1], p[2]);
    }
    s
}

fn points_bin_of(cloud: &[[f32; 6]]) -> Vec<u8> {
    let mut b = (cloud.len() as u64).to_le_bytes().to_vec();
    for (i, p) in cloud.iter().enumerate() {
        b.extend((i as u64 + 1).to_le_bytes());
        p[..3]
            .iter()
            .for_each(|v| b.extend((*v as f64).to_le_bytes()));
        b.extend(p[3..6].iter().map(|&v| to_u8(v)));
        // Error 0, an empty track.
        b.extend(0f64.to_le_bytes());
        b.extend(0u64.to_le_bytes());
    }
    b
}
