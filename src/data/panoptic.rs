//! The Dynamic 3D Gaussians layout of CMU Panoptic: {train,test}_meta.json
//! with w, h, k[T][C] (3x3), w2c[T][C] (4x4, OpenCV axes), fn[T][C] (image
//! names under ims/), cam_id[T][C]; masks under seg/ as PNG (docs/formats.md).
use super::json::{self, Fields};
use super::{check_camera, DataError, Split, View};
use crate::camera::Camera;
use serde_json::Value;
use std::path::Path;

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
