//! The Dynamic 3D Gaussians layout of CMU Panoptic: {train,test}_meta.json
//! with w, h, k[T][C] (3x3), w2c[T][C] (4x4, OpenCV axes), fn[T][C] (image
//! names under ims/), cam_id[T][C]; masks under seg/ as PNG (docs/formats.md).
//! Read by `load_panoptic`, written by `PanopticWriter`.
use super::json::{self, Fields};
use super::{check_camera, write_picture, DataError, Picture, Split, Stored, View};
use crate::camera::Camera;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A camera from its intrinsics `k` and row-major world-to-camera `w2c`.
fn camera_of(width: u32, height: u32, k: &[[f64; 3]; 3], w2c: &[[f64; 4]; 4]) -> Camera {
    Camera {
        width,
        height,
        fx: k[0][0],
        fy: k[1][1],
        cx: k[0][2],
        cy: k[1][2],
        world_to_camera: glam::DMat4::from_cols_array_2d(w2c).transpose(),
    }
}

pub fn load_panoptic(dir: &Path, split: Split) -> Result<Vec<View>, DataError> {
    let path = dir.join(match split {
        Split::Train => "train_meta.json",
        Split::Test => "test_meta.json",
        Split::Val => {
            return Err(DataError::Invalid {
                path: dir.into(),
                problem: "Panoptic datasets have train and test splits, no val".into(),
            })
        }
    });
    let v = json::read(&path)?;
    let top = Fields::new(&v, &path, "meta");
    let (width, height) = (top.u32("w")?, top.u32("h")?);
    let (ks, w2cs, names, ids) = (
        top.array("k")?,
        top.array("w2c")?,
        top.array("fn")?,
        top.array("cam_id")?,
    );
    let steps = names.len();
    if steps == 0 || ks.len() != steps || w2cs.len() != steps || ids.len() != steps {
        return Err(top.error(format!(
            "k, w2c, fn and cam_id need the same number of timestamps (> 0), got {}, {}, {}, {}",
            ks.len(),
            w2cs.len(),
            steps,
            ids.len()
        )));
    }
    let row = |list: &'_ Value, t: usize, key: &str| -> Result<Vec<Value>, DataError> {
        list.as_array()
            .cloned()
            .ok_or_else(|| top.error(format!("{key}[{t}] is not an array")))
    };
    let mut views = Vec::new();
    for t in 0..steps {
        let (k_t, w_t, n_t, i_t) = (
            row(&ks[t], t, "k")?,
            row(&w2cs[t], t, "w2c")?,
            row(&names[t], t, "fn")?,
            row(&ids[t], t, "cam_id")?,
        );
        if k_t.len() != n_t.len() || w_t.len() != n_t.len() || i_t.len() != n_t.len() {
            return Err(top.error(format!(
                "timestamp {t}: k, w2c, fn and cam_id list different camera counts"
            )));
        }
        let time = if steps > 1 {
            t as f64 / (steps - 1) as f64
        } else {
            0.0
        };
        for c in 0..n_t.len() {
            let what = format!("timestamp {t} camera {c}");
            let bad = |field: &str| top.error(format!("{what}: {field} is malformed"));
            let k = json::matrix::<3>(&k_t[c]).ok_or_else(|| bad("k (3x3)"))?;
            let w2c = json::matrix::<4>(&w_t[c]).ok_or_else(|| bad("w2c (4x4)"))?;
            let name = n_t[c].as_str().ok_or_else(|| bad("fn"))?;
            let id = i_t[c].as_u64().ok_or_else(|| bad("cam_id"))? as usize;
            let camera = camera_of(width, height, &k, &w2c);
            check_camera(&camera, &path, &what)?;
            let mask = dir.join("seg").join(Path::new(name).with_extension("png"));
            views.push(View {
                camera,
                time,
                image: dir.join("ims").join(name),
                mask: mask.is_file().then_some(mask),
                camera_id: id,
                file_size: (width, height),
                lens: None,
            });
        }
    }
    Ok(views)
}

/// Writes one split of the layout as `load_panoptic` reads it: each view's
/// JPEG under ims/ and mask under seg/ as it is added, then the split's
/// meta file; the point cloud with `write_point_cloud`.
pub struct PanopticWriter {
    dir: PathBuf,
    split: Split,
    size: (u32, u32),
    /// Per timestamp, per camera: k, w2c, fn and cam_id as JSON text.
    timestamps: Vec<[Vec<String>; 4]>,
}

impl PanopticWriter {
    /// The `split` (train or test) of a rig whose images are `size` pixels.
    pub fn new(dir: &Path, split: Split, size: (u32, u32)) -> Self {
        Self {
            dir: dir.into(),
            split,
            size,
            timestamps: Vec::new(),
        }
    }

    /// The image of camera `id` at timestamp index `frame` (added in order
    /// of time, every camera of a timestamp in turn).
    pub fn add(
        &mut self,
        frame: usize,
        id: u32,
        camera: &Camera,
        image: Picture,
    ) -> Result<(), DataError> {
        let name = format!("{id}/{frame:06}");
        write_picture(
            &self.dir.join(format!("ims/{name}.jpg")),
            image,
            Stored::Jpeg,
        )?;
        write_picture(
            &self.dir.join(format!("seg/{name}.png")),
            image,
            Stored::MaskPng,
        )?;
        if self.timestamps.len() <= frame {
            self.timestamps.resize_with(frame + 1, Default::default);
        }
        let k = camera.k();
        let k: Vec<String> = k
            .iter()
            .map(|r| format!("[{}, {}, {}]", r[0], r[1], r[2]))
            .collect();
        let [ks, w2cs, names, ids] = &mut self.timestamps[frame];
        ks.push(format!("[{}]", k.join(", ")));
        w2cs.push(json::matrix_text(&camera.world_to_camera));
        names.push(format!("\"{name}.jpg\""));
        ids.push(id.to_string());
        Ok(())
    }

    /// Writes the split's meta file; the files written.
    pub fn finish(self) -> Result<usize, DataError> {
        let list = |field: usize| -> String {
            let rows: Vec<String> = self
                .timestamps
                .iter()
                .map(|t| format!("[{}]", t[field].join(", ")))
                .collect();
            rows.join(", ")
        };
        let json = format!(
            "{{\"w\": {}, \"h\": {}, \"k\": [{}], \"w2c\": [{}], \"fn\": [{}], \"cam_id\": [{}]}}\n",
            self.size.0,
            self.size.1,
            list(0),
            list(1),
            list(2),
            list(3)
        );
        let meta = match self.split {
            Split::Test => "test_meta.json",
            _ => "train_meta.json",
        };
        crate::fsutil::write_file(&self.dir.join(meta), json.as_bytes())?;
        let images: usize = self.timestamps.iter().map(|t| t[0].len()).sum();
        Ok(2 * images + 1)
    }
}

/// Writes the layout's initial point cloud, init_pt_cld.npz: rows of seven
/// floats, `cloud`'s x y z r g b (colours in [0, 1]) and seg = 1.
pub fn write_point_cloud(dir: &Path, cloud: &[[f32; 6]]) -> Result<(), DataError> {
    let rows: Vec<f32> = cloud
        .iter()
        .flat_map(|p| p.iter().copied().chain([1.0]))
        .collect();
    super::write_npz_f32(&dir.join("init_pt_cld.npz"), "data", &rows, 7)
}
