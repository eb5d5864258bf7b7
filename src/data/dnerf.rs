//! D-NeRF: transforms_{train,val,test}.json with camera_angle_x and frames
//! {file_path (no extension), time, transform_matrix = camera-to-world in
//! OpenGL axes}; RGBA PNGs whose size gives the intrinsics (docs/formats.md).
//! Read by `load_dnerf`, written by `DnerfWriter`.
use super::json::{self, Fields};
use super::{
    check_camera, world_to_camera_from_opengl, write_picture, DataError, Picture, Split, Stored,
    View,
};
use crate::camera::Camera;
use std::path::{Path, PathBuf};

pub fn load_dnerf(dir: &Path, split: Split) -> Result<Vec<View>, DataError> {
    let path = dir.join(format!("transforms_{}.json", split.name()));
    let v = json::read(&path)?;
    let top = Fields::new(&v, &path, "transforms");
    let angle = top.f64("camera_angle_x")?;
    if !(angle > 0.0 && angle < std::f64::consts::PI) {
        return Err(top.error(format!("camera_angle_x {angle} is not in (0, pi)")));
    }
    let frames = top.array("frames")?;
    let mut size = None;
    let mut views = Vec::with_capacity(frames.len());
    for (i, frame) in frames.iter().enumerate() {
        let f = Fields::new(frame, &path, format!("frames[{i}]"));
        let file = f.str("file_path")?;
        let image = dir.join(format!("{}.png", file.trim_start_matches("./")));
        let time = f.f64("time")?;
        if !(0.0..=1.0).contains(&time) {
            return Err(f.error(format!("time {time} is outside [0, 1]")));
        }
        let c2w_gl = f.mat4("transform_matrix")?;
        // All frames of a split share one size; read it from the first image.
        let (width, height) = match size {
            Some(s) => s,
            None => {
                let s = image::image_dimensions(&image).map_err(|e| DataError::Invalid {
                    path: image.clone(),
                    problem: format!("cannot read the image size: {e}"),
                })?;
                size = Some(s);
                s
            }
        };
        let focal = 0.5 * width as f64 / (0.5 * angle).tan();
        let camera = Camera {
            width,
            height,
            fx: focal,
            fy: focal,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
            world_to_camera: world_to_camera_from_opengl(c2w_gl),
        };
        check_camera(&camera, &path, &format!("frames[{i}]"))?;
        views.push(View {
            camera,
            time,
            image,
            mask: None,
            camera_id: i,
            file_size: (width, height),
            lens: None,
        });
    }
    Ok(views)
}

/// Writes one D-NeRF split as `load_dnerf` reads it: each view's RGBA PNG
/// as it is added (`<split>/r_<i>.png`), then `transforms_<split>.json`.
pub struct DnerfWriter {
    dir: PathBuf,
    split: Split,
    camera_angle_x: f64,
    /// The JSON line of each view added.
    frames: Vec<String>,
}

impl DnerfWriter {
    /// Views of `split` under `dir`, all with the horizontal field of view
    /// `camera_angle_x` (radians).
    pub fn new(dir: &Path, split: Split, camera_angle_x: f64) -> Self {
        Self {
            dir: dir.into(),
            split,
            camera_angle_x,
            frames: Vec::new(),
        }
    }

    /// The next view: its time, camera and image.
    pub fn add(&mut self, time: f64, camera: &Camera, image: Picture) -> Result<(), DataError> {
        let (split, i) = (self.split.name(), self.frames.len());
        let file = format!("{split}/r_{i:03}");
        write_picture(
            &self.dir.join(format!("{file}.png")),
            image,
            Stored::RgbaPng,
        )?;
        self.frames.push(format!(
            "    {{\"file_path\": \"./{file}\", \"time\": {time}, \"transform_matrix\": {}}}",
            json::matrix_text(&camera.camera_to_world_opengl())
        ));
        Ok(())
    }

    /// Writes the split's transforms file; the files written.
    pub fn finish(self) -> Result<usize, DataError> {
        let json = format!(
            "{{\n  \"camera_angle_x\": {},\n  \"frames\": [\n{}{}  ]\n}}\n",
            self.camera_angle_x,
            self.frames.join(",\n"),
            if self.frames.is_empty() { "" } else { "\n" }
        );
        let path = self
            .dir
            .join(format!("transforms_{}.json", self.split.name()));
        crate::fsutil::write_file(&path, json.as_bytes())?;
        Ok(self.frames.len() + 1)
    }
}
