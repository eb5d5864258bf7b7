//! nerfstudio's `transforms.json`, as `ns-process-data` (nerfstudio 1.1)
//! writes it: `frames` of {file_path, transform_matrix = camera-to-world in
//! OpenGL axes, optional mask_path, time}; intrinsics fl_x, fl_y, cx, cy, w,
//! h, camera_model and distortion k1..k4, p1, p2 at the top or per frame
//! (a top-level key holds for every frame, as nerfstudio reads it). Pixel centres at (i + 0.5, j + 0.5), as ours.
//! Splits: `train_filenames` / `val_filenames` / `test_filenames` when
//! given; else every frame trains (and `split_views` holds some out).
//! Time: the frames' `time` in [0, 1]; without it, the order of the image
//! names, per camera when the images lie in one folder per camera.
//! Read by `load_nerfstudio`, written by `NerfstudioWriter`.
use super::json::{self, Fields};
use super::lens::{pinhole_for, Distortion, Lens};
use super::{
    check_camera, world_to_camera_from_opengl, write_picture, DataError, Picture, Split, Stored,
    View,
};
use crate::camera::Camera;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const FILE: &str = "transforms.json";

/// One frame's fields, falling back to the top level's.
struct Frame<'a> {
    own: Fields<'a>,
    top: &'a Fields<'a>,
}

impl Frame<'_> {
    /// As nerfstudio reads them: a key at the top level holds for every
    /// frame; else each frame gives its own.
    fn fields(&self, key: &str) -> &Fields<'_> {
        if self.top.has(key) {
            self.top
        } else {
            &self.own
        }
    }

    fn f64(&self, key: &str) -> Result<f64, DataError> {
        self.fields(key).f64(key)
    }

    fn opt_f64(&self, key: &str) -> Result<Option<f64>, DataError> {
        self.fields(key).opt_f64(key)
    }

    fn coefficient(&self, key: &str) -> Result<f64, DataError> {
        Ok(self.opt_f64(key)?.unwrap_or(0.0))
    }

    fn distortion(&self) -> Result<Option<Distortion>, DataError> {
        let model = match self.fields("camera_model").has("camera_model") {
            true => self.fields("camera_model").str("camera_model")?,
            false => "OPENCV",
        };
        let k = |i: usize| self.coefficient(&format!("k{i}"));
        Ok(match model {
            "PINHOLE" | "SIMPLE_PINHOLE" => None,
            "OPENCV" | "SIMPLE_RADIAL" | "RADIAL" => Some(Distortion::RadialTangential {
                k: [k(1)?, k(2)?, k(3)?],
                p: [self.coefficient("p1")?, self.coefficient("p2")?],
            }),
            "OPENCV_FISHEYE" => Some(Distortion::Fisheye {
                k: [k(1)?, k(2)?, k(3)?, k(4)?],
            }),
            other => {
                return Err(self.own.error(format!(
                    "camera_model {other:?} is not supported (PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV or OPENCV_FISHEYE)"
                )))
            }
        })
    }

    fn view(&self, dir: &Path) -> Result<View, DataError> {
        let (w, h) = (self.fields("w").u32("w")?, self.fields("h").u32("h")?);
        let fx = self.f64("fl_x")?;
        let fy = self.opt_f64("fl_y")?.unwrap_or(fx);
        let cx = self.opt_f64("cx")?.unwrap_or(0.5 * w as f64);
        let cy = self.opt_f64("cy")?.unwrap_or(0.5 * h as f64);
        let w2c = world_to_camera_from_opengl(self.own.mat4("transform_matrix")?);
        let (camera, lens) = pinhole_for(w, h, [fx, fy, cx, cy], self.distortion()?, w2c);
        let mask = match self.own.has("mask_path") {
            true => Some(relative(dir, self.own.str("mask_path")?)),
            false => None,
        };
        Ok(View {
            camera,
            time: 0.0,
            image: relative(dir, self.own.str("file_path")?),
            mask,
            camera_id: 0,
            file_size: (w, h),
            lens,
        })
    }
}

/// A path the file gives relative to the dataset folder.
fn relative(dir: &Path, name: &str) -> PathBuf {
    dir.join(name.trim_start_matches("./"))
}

/// The frames of `split` (indices into `frames`) by the file's split lists.
fn split_frames(top: &Fields, frames: &[Value], split: Split) -> Result<Vec<usize>, DataError> {
    let key = format!("{}_filenames", split.name());
    if !top.has("train_filenames") {
        return Ok(match split {
            Split::Train => (0..frames.len()).collect(),
            _ => Vec::new(),
        });
    }
    if !top.has(&key) {
        return Ok(Vec::new());
    }
    let names: Vec<String> = top
        .array(&key)?
        .iter()
        .map(|v| v.as_str().map(|s| s.trim_start_matches("./").to_string()))
        .collect::<Option<_>>()
        .ok_or_else(|| top.error(format!("{key} is not a list of file names")))?;
    let selected: Vec<usize> = (0..frames.len())
        .filter(|&i| {
            let name = frames[i]["file_path"].as_str().unwrap_or_default();
            names.iter().any(|n| n == name.trim_start_matches("./"))
        })
        .collect();
    if selected.len() != names.len() {
        return Err(top.error(format!(
            "{key} lists {} files, {} of them are frames' file_path",
            names.len(),
            selected.len()
        )));
    }
    Ok(selected)
}

pub fn load_nerfstudio(dir: &Path, split: Split) -> Result<Vec<View>, DataError> {
    let path = dir.join(FILE);
    let v = json::read(&path)?;
    let top = Fields::new(&v, &path, "transforms");
    let frames = top.array("frames")?;
    if frames.is_empty() {
        return Err(top.error("no frames".into()));
    }
    // Every frame is read (times and cameras come from all of them), the
    // split's are returned.
    let mut views = Vec::with_capacity(frames.len());
    let mut times = Vec::with_capacity(frames.len());
    for (i, frame) in frames.iter().enumerate() {
        let f = Frame {
            own: Fields::new(frame, &path, format!("frames[{i}]")),
            top: &top,
        };
        let view = f.view(dir)?;
        check_camera(&view.camera, &path, &format!("frames[{i}]"))?;
        times.push(f.own.opt_f64("time")?);
        if let Some(t) = times[i].filter(|t| !(0.0..=1.0).contains(t)) {
            return Err(f.own.error(format!("time {t} is outside [0, 1]")));
        }
        views.push(view);
    }
    assign_times_and_cameras(&mut views, &times, &path)?;
    let selected = split_frames(&top, frames, split)?;
    Ok(selected.into_iter().map(|i| views[i].clone()).collect())
}

/// Cameras are the images' folders (one frame per camera when all lie in
/// one folder); times are the frames' own, else each camera's frames in
/// the order of their names, spread over [0, 1].
fn assign_times_and_cameras(
    views: &mut [View],
    times: &[Option<f64>],
    path: &Path,
) -> Result<(), DataError> {
    let folder = |v: &View| v.image.parent().map(Path::to_path_buf);
    let mut folders: BTreeMap<Option<PathBuf>, Vec<usize>> = BTreeMap::new();
    for (i, v) in views.iter().enumerate() {
        folders.entry(folder(v)).or_default().push(i);
    }
    let per_folder = folders.len() > 1;
    for (camera, members) in folders.values().enumerate() {
        for &i in members {
            views[i].camera_id = if per_folder { camera } else { i };
        }
    }
    match times.iter().filter(|t| t.is_some()).count() {
        0 => {
            let groups: Vec<Vec<usize>> = if per_folder {
                folders.into_values().collect()
            } else {
                vec![(0..views.len()).collect()]
            };
            for mut group in groups {
                group.sort_by(|&a, &b| views[a].image.cmp(&views[b].image));
                let last = (group.len() - 1).max(1) as f64;
                for (rank, &i) in group.iter().enumerate() {
                    views[i].time = rank as f64 / last;
                }
            }
            Ok(())
        }
        n if n == views.len() => {
            for (v, t) in views.iter_mut().zip(times) {
                v.time = t.unwrap();
            }
            Ok(())
        }
        _ => {
            let i = times.iter().position(Option::is_none).unwrap();
            Err(DataError::Invalid {
                path: path.into(),
                problem: format!(
                    "frames[{i}]: missing field \"time\" (some frames have one: give it for all or none)"
                ),
            })
        }
    }
}

/// The point cloud `ply_file_path` names (ns-process-data's sparse_pc.ply,
/// in the frames' world), if any.
pub fn nerfstudio_cloud(dir: &Path) -> Result<Option<Vec<[f32; 6]>>, DataError> {
    let path = dir.join(FILE);
    let v = json::read(&path)?;
    let top = Fields::new(&v, &path, "transforms");
    if !top.has("ply_file_path") {
        return Ok(None);
    }
    let ply = relative(dir, top.str("ply_file_path")?);
    let points = crate::splat::ply::read_points(&ply).map_err(|e| DataError::Invalid {
        path: path.clone(),
        problem: format!("ply_file_path: {e}"),
    })?;
    Ok(Some(points))
}

/// Writes the layout as `load_nerfstudio` reads it: each view's JPEG and
/// mask (one folder per camera) as it is added, then transforms.json (the
/// first view's size and OPENCV lens for all, the test views in
/// `test_filenames`) and the point cloud as sparse_pc.ply.
pub struct NerfstudioWriter {
    dir: PathBuf,
    /// w, h and the lens's keys, from the first view.
    intrinsics: Option<String>,
    frames: Vec<String>,
    train: Vec<String>,
    test: Vec<String>,
}

impl NerfstudioWriter {
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.into(),
            intrinsics: None,
            frames: Vec::new(),
            train: Vec::new(),
            test: Vec::new(),
        }
    }

    /// The image of camera `id` at timestamp index `frame` and `time`, seen
    /// through `lens`; `test` puts it in the test split. Returns its path in
    /// the dataset.
    #[allow(clippy::too_many_arguments)]
    pub fn add(
        &mut self,
        frame: usize,
        id: u32,
        test: bool,
        time: f64,
        camera: &Camera,
        lens: &Lens,
        image: Picture,
    ) -> Result<String, DataError> {
        let path = self.dir.join(FILE);
        let [fx, fy, cx, cy, k1, k2, p1, p2] = lens.opencv().ok_or_else(|| DataError::Invalid {
            path: path.clone(),
            problem: "the OPENCV camera model cannot hold this lens".into(),
        })?;
        self.intrinsics.get_or_insert_with(|| {
            format!(
                "\"w\": {}, \"h\": {}, \"fl_x\": {fx}, \"fl_y\": {fy}, \"cx\": {cx}, \"cy\": {cy},\n  \"k1\": {k1}, \"k2\": {k2}, \"p1\": {p1}, \"p2\": {p2}",
                camera.width, camera.height
            )
        });
        let (file, mask) = (
            format!("images/cam{id:02}/{frame:05}.jpg"),
            format!("masks/cam{id:02}/{frame:05}.png"),
        );
        write_picture(&self.dir.join(&file), image, Stored::Jpeg)?;
        write_picture(&self.dir.join(&mask), image, Stored::MaskPng)?;
        self.frames.push(format!(
            "    {{\"file_path\": \"{file}\", \"mask_path\": \"{mask}\", \"time\": {time}, \"transform_matrix\": {}}}",
            json::matrix_text(&camera.camera_to_world_opengl())
        ));
        let names = if test {
            &mut self.test
        } else {
            &mut self.train
        };
        names.push(format!("\"{file}\""));
        Ok(file)
    }

    /// Writes transforms.json and `cloud` (x y z r g b, colours in [0, 1])
    /// as sparse_pc.ply; the files written.
    pub fn finish(self, cloud: &[[f32; 6]]) -> Result<usize, DataError> {
        let json = format!(
            "{{\n  \"camera_model\": \"OPENCV\",\n  {},\n  \"ply_file_path\": \"sparse_pc.ply\",\n  \"train_filenames\": [{}],\n  \"test_filenames\": [{}],\n  \"frames\": [\n{}\n  ]\n}}\n",
            self.intrinsics.unwrap_or_default(),
            self.train.join(", "),
            self.test.join(", "),
            self.frames.join(",\n")
        );
        crate::fsutil::write_file(&self.dir.join(FILE), json.as_bytes())?;
        write_points(&self.dir.join("sparse_pc.ply"), cloud)?;
        Ok(2 * self.frames.len() + 2)
    }
}

/// A point cloud (x y z r g b, colours in [0, 1]) as the PLY of 8-bit
/// colours that ns-process-data writes.
fn write_points(path: &Path, cloud: &[[f32; 6]]) -> Result<(), DataError> {
    let positions: Vec<[f32; 3]> = cloud.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let byte = crate::render::to_u8;
    let colours: Vec<[u8; 3]> = cloud
        .iter()
        .map(|p| [byte(p[3]), byte(p[4]), byte(p[5])])
        .collect();
    let vertices = crate::splat::ply::Vertices {
        positions: &positions,
        normals: None,
        colours: Some(&colours),
    };
    crate::splat::ply::write_points(path, &vertices).map_err(|e| DataError::Invalid {
        path: path.into(),
        problem: e.to_string(),
    })
}
