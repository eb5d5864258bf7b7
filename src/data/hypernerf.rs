//! HyperNeRF / Nerfies captures (google/hypernerf, google/nerfies): a
//! monocular video with `dataset.json` {ids, train_ids, val_ids},
//! `metadata.json` {id: {time_id or warp_id, camera_id}}, `camera/<id>.json`
//! {orientation (world-to-camera rotation, rows the camera's OpenCV axes),
//! position (its centre), focal_length, pixel_aspect_ratio (fy = f x it),
//! principal_point, skew (0 only), radial_distortion [k1, k2, k3],
//! tangential_distortion (or tangential) [p1, p2], image_size [w, h]},
//! images `rgb/<N>x/<id>.png` (the finest N present; intrinsics scaled by
//! 1/N), `scene.json` {scale, center}: positions and `points.npy` become
//! (p - center) x scale. Times: time_id (else warp_id) over the largest,
//! in [0, 1]. val_ids are the test split. Read by `load_hypernerf`, written
//! by `HyperNerfWriter`.
use super::json::{self, Fields};
use super::lens::{pinhole_for, Distortion, Lens};
use super::{check_camera, read_npy, write_picture, DataError, Picture, Split, Stored, View};
use crate::camera::Camera;
use glam::{DMat3, DMat4, DVec3};
use serde_json::Value;
use std::path::{Path, PathBuf};

pub const DATASET: &str = "dataset.json";
pub const METADATA: &str = "metadata.json";
pub const SCENE: &str = "scene.json";

/// scene.json's normalisation: world points become (p - center) x scale.
struct Normalisation {
    scale: f64,
    center: DVec3,
}

fn vector<const N: usize>(f: &Fields, key: &str) -> Result<[f64; N], DataError> {
    let a = f.array(key)?;
    let values: Option<Vec<f64>> = a.iter().map(json::number).collect();
    match values {
        Some(v) if v.len() == N => Ok(v.try_into().unwrap()),
        _ => Err(f.error(format!("field {key:?} is not {N} numbers"))),
    }
}

fn normalisation(dir: &Path) -> Result<Normalisation, DataError> {
    let path = dir.join(SCENE);
    if !path.is_file() {
        return Ok(Normalisation {
            scale: 1.0,
            center: DVec3::ZERO,
        });
    }
    let v = json::read(&path)?;
    let f = Fields::new(&v, &path, "scene");
    let scale = f.f64("scale")?;
    if scale <= 0.0 {
        return Err(f.error(format!("scale {scale} is not positive")));
    }
    Ok(Normalisation {
        scale,
        center: DVec3::from(vector::<3>(&f, "center")?),
    })
}

/// The finest `rgb/<N>x` folder and its N.
fn image_folder(dir: &Path) -> Result<(PathBuf, u32), DataError> {
    (1..=16)
        .map(|n| (dir.join(format!("rgb/{n}x")), n))
        .find(|(p, _)| p.is_dir())
        .ok_or_else(|| DataError::Invalid {
            path: dir.join("rgb"),
            problem: "no rgb/<N>x image folder (rgb/1x, rgb/2x, ...)".into(),
        })
}

/// One camera file, its image at 1/`n` of the camera's size.
fn view_of(dir: &Path, id: &str, n: u32, world: &Normalisation) -> Result<View, DataError> {
    let path = dir.join("camera").join(format!("{id}.json"));
    let v = json::read(&path)?;
    let f = Fields::new(&v, &path, "camera");
    let rows = json::matrix::<3>(f.get("orientation")?)
        .ok_or_else(|| f.error("field \"orientation\" is not a 3x3 matrix of numbers".into()))?;
    let rotation = DMat3::from_cols_array_2d(&rows).transpose();
    let centre = (DVec3::from(vector::<3>(&f, "position")?) - world.center) * world.scale;
    let skew = f.opt_f64("skew")?.unwrap_or(0.0);
    if skew != 0.0 {
        return Err(f.error(format!(
            "skew {skew}: only cameras without skew are supported"
        )));
    }
    let focal = f.f64("focal_length")?;
    let aspect = f.opt_f64("pixel_aspect_ratio")?.unwrap_or(1.0);
    let [cx, cy] = vector::<2>(&f, "principal_point")?;
    let [w, h] = vector::<2>(&f, "image_size")?;
    let tangential = ["tangential_distortion", "tangential"]
        .into_iter()
        .find(|k| f.has(k));
    let distortion = Distortion::RadialTangential {
        k: match f.has("radial_distortion") {
            true => vector::<3>(&f, "radial_distortion")?,
            false => [0.0; 3],
        },
        p: match tangential {
            Some(key) => vector::<2>(&f, key)?,
            None => [0.0; 2],
        },
    };
    let s = 1.0 / n as f64;
    let size = ((w * s).round() as u32, (h * s).round() as u32);
    let translation = -(rotation * centre);
    let w2c = DMat4::from_cols(
        rotation.x_axis.extend(0.0),
        rotation.y_axis.extend(0.0),
        rotation.z_axis.extend(0.0),
        translation.extend(1.0),
    );
    let intrinsics = [focal * s, focal * aspect * s, cx * s, cy * s];
    let (camera, lens) = pinhole_for(size.0, size.1, intrinsics, Some(distortion), w2c);
    check_camera(&camera, &path, "camera")?;
    Ok(View {
        camera,
        time: 0.0,
        image: dir.join(format!("rgb/{n}x/{id}.png")),
        mask: None,
        camera_id: 0,
        file_size: size,
        lens,
    })
}

/// An id list of dataset.json.
fn ids<'a>(f: &Fields<'a>, key: &str) -> Result<Vec<&'a str>, DataError> {
    f.array(key)?
        .iter()
        .map(Value::as_str)
        .collect::<Option<_>>()
        .ok_or_else(|| f.error(format!("field {key:?} is not a list of id strings")))
}

/// Every id's time: its time_id (else warp_id) over the largest.
fn times(dir: &Path, all: &[&str]) -> Result<Vec<f64>, DataError> {
    let path = dir.join(METADATA);
    let v = json::read(&path)?;
    let mut steps = Vec::with_capacity(all.len());
    for id in all {
        let entry = v.get(*id).ok_or_else(|| DataError::Invalid {
            path: path.clone(),
            problem: format!("no entry for id {id:?}"),
        })?;
        let f = Fields::new(entry, &path, format!("{id:?}"));
        let key = if f.has("time_id") {
            "time_id"
        } else {
            "warp_id"
        };
        steps.push(f.u32(key)? as f64);
    }
    let last = steps.iter().copied().fold(0.0, f64::max).max(1.0);
    Ok(steps.into_iter().map(|s| s / last).collect())
}

pub fn load_hypernerf(dir: &Path, split: Split) -> Result<Vec<View>, DataError> {
    let path = dir.join(DATASET);
    let v = json::read(&path)?;
    let f = Fields::new(&v, &path, "dataset");
    let all = ids(&f, "ids")?;
    let key = match split {
        Split::Train => "train_ids",
        Split::Test => "val_ids",
        Split::Val => "",
    };
    let wanted = if f.has(key) {
        ids(&f, key)?
    } else {
        Vec::new()
    };
    if let Some(stray) = wanted.iter().find(|id| !all.contains(id)) {
        return Err(f.error(format!("{key} lists {stray:?}, which is not in ids")));
    }
    let times = times(dir, &all)?;
    let world = normalisation(dir)?;
    let (_, n) = image_folder(dir)?;
    let mut views = Vec::with_capacity(wanted.len());
    for id in wanted {
        let index = all.iter().position(|a| *a == id).unwrap();
        let mut view = view_of(dir, id, n, &world)?;
        view.time = times[index];
        view.camera_id = index;
        views.push(view);
    }
    Ok(views)
}

/// points.npy (N x 3, the capture's static background), normalised; grey.
pub fn hypernerf_cloud(dir: &Path) -> Result<Option<Vec<[f32; 6]>>, DataError> {
    let path = dir.join("points.npy");
    if !path.is_file() {
        return Ok(None);
    }
    let (shape, data) = read_npy(&path)?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(DataError::Invalid {
            path,
            problem: format!("shape {shape:?}, N x 3 expected"),
        });
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(DataError::Invalid {
            path,
            problem: format!("point {} is not finite", i / 3),
        });
    }
    let world = normalisation(dir)?;
    Ok(Some(
        data.chunks(3)
            .map(|p| {
                let q = (DVec3::new(p[0], p[1], p[2]) - world.center) * world.scale;
                [q.x as f32, q.y as f32, q.z as f32, 0.5, 0.5, 0.5]
            })
            .collect(),
    ))
}

/// Writes one moving camera as `load_hypernerf` reads it: each view's RGB
/// PNG in rgb/2x/ and its camera file (at twice the image's size, as
/// HyperNeRF's 2x folder has it) as it is added, then dataset.json,
/// metadata.json, scene.json and points.npy. The files' world is the
/// scene's divided by `scale` and moved by `center`, so that the reader's
/// (p - center) x scale gives the scene back.
pub struct HyperNerfWriter {
    dir: PathBuf,
    scale: f64,
    center: DVec3,
    /// scene.json's depth bounds, in the files' units.
    near_far: [f64; 2],
    ids: Vec<String>,
    train_ids: Vec<String>,
    val_ids: Vec<String>,
    metadata: Vec<String>,
}

impl HyperNerfWriter {
    pub fn new(dir: &Path, scale: f64, center: [f64; 3], near_far: [f64; 2]) -> Self {
        Self {
            dir: dir.into(),
            scale,
            center: DVec3::from(center),
            near_far,
            ids: Vec::new(),
            train_ids: Vec::new(),
            val_ids: Vec::new(),
            metadata: Vec::new(),
        }
    }

    /// View `id` at time index `step`, seen through `lens`; `train` puts it
    /// in train_ids, else val_ids. Returns its image's path in the dataset.
    pub fn add(
        &mut self,
        id: &str,
        step: u32,
        train: bool,
        camera: &Camera,
        lens: &Lens,
        image: Picture,
    ) -> Result<String, DataError> {
        let file = format!("rgb/2x/{id}.png");
        write_picture(&self.dir.join(&file), image, Stored::RgbPng)?;
        let json = self.camera_json(camera, lens)?;
        crate::fsutil::write_file(&self.dir.join(format!("camera/{id}.json")), json.as_bytes())?;
        self.metadata.push(format!(
            "  \"{id}\": {{\"warp_id\": {step}, \"appearance_id\": {step}, \"camera_id\": 0, \"time_id\": {step}}}"
        ));
        self.ids.push(format!("\"{id}\""));
        let split = if train {
            &mut self.train_ids
        } else {
            &mut self.val_ids
        };
        split.push(format!("\"{id}\""));
        Ok(file)
    }

    /// A camera file at twice `camera`'s size, in the files' world.
    fn camera_json(&self, camera: &Camera, lens: &Lens) -> Result<String, DataError> {
        let Distortion::RadialTangential { k, p } = lens.distortion else {
            return Err(DataError::Invalid {
                path: self.dir.join("camera"),
                problem: "HyperNeRF's cameras hold radial-tangential lenses only".into(),
            });
        };
        let r = DMat3::from_mat4(camera.world_to_camera);
        let position = camera.camera_to_world().w_axis.truncate() / self.scale + self.center;
        let rows: Vec<String> = (0..3)
            .map(|i| format!("[{}, {}, {}]", r.col(0)[i], r.col(1)[i], r.col(2)[i]))
            .collect();
        let c = camera;
        Ok(format!(
            "{{\n  \"orientation\": [{}],\n  \"position\": [{}, {}, {}],\n  \"focal_length\": {},\n  \"pixel_aspect_ratio\": {},\n  \"principal_point\": [{}, {}],\n  \"skew\": 0.0,\n  \"radial_distortion\": [{}, {}, {}],\n  \"tangential_distortion\": [{}, {}],\n  \"image_size\": [{}, {}]\n}}\n",
            rows.join(", "), position.x, position.y, position.z, 2.0 * c.fx, c.fy / c.fx,
            2.0 * c.cx, 2.0 * c.cy, k[0], k[1], k[2], p[0], p[1], 2 * c.width, 2 * c.height
        ))
    }

    /// Writes the listings, the normalisation and `cloud`'s positions (x y z
    /// of each row) as points.npy; the files written.
    pub fn finish(self, cloud: &[[f32; 6]]) -> Result<usize, DataError> {
        let write = |name: &str, text: String| {
            crate::fsutil::write_file(&self.dir.join(name), text.as_bytes())
        };
        write(
            DATASET,
            format!(
                "{{\n  \"count\": {}, \"num_exemplars\": {},\n  \"ids\": [{}],\n  \"train_ids\": [{}],\n  \"val_ids\": [{}]\n}}\n",
                self.ids.len(),
                self.train_ids.len(),
                self.ids.join(", "),
                self.train_ids.join(", "),
                self.val_ids.join(", ")
            ),
        )?;
        write(METADATA, format!("{{\n{}\n}}\n", self.metadata.join(",\n")))?;
        let [cx, cy, cz] = self.center.to_array();
        let [near, far] = self.near_far;
        write(
            SCENE,
            format!(
                "{{\"scale\": {}, \"center\": [{cx}, {cy}, {cz}], \"near\": {near}, \"far\": {far}}}\n",
                self.scale
            ),
        )?;
        let raw: Vec<f64> = cloud
            .iter()
            .flat_map(|p| {
                let q =
                    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) / self.scale + self.center;
                [q.x, q.y, q.z]
            })
            .collect();
        let npy = super::npy_f64(&raw, raw.len() / 3, 3);
        crate::fsutil::write_file(&self.dir.join("points.npy"), &npy)?;
        Ok(2 * self.ids.len() + 4)
    }
}
