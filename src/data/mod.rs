//! Datasets as the trainer and the `render` command see them: views (a
//! camera, a timestamp in [0, 1], an image file and an optional mask file).
//! One module per layout (docs/formats.md) with its reader and its writer
//! (what `synth` writes through); plus single camera files.
mod capture;
mod check;
mod colmap;
mod dnerf;
mod hypernerf;
mod images;
pub mod json;
mod lens;
mod n3dv;
mod nerfstudio;
mod npz;
mod panoptic;
mod split;

pub use capture::{detect, detect_format, fingerprint, load_views, point_cloud, Capture, Format};
pub use check::{check, Report};
pub use colmap::ColmapWriter;
pub use dnerf::{load_dnerf, DnerfWriter};
pub use hypernerf::HyperNerfWriter;
pub use images::{load_image, load_images, write_picture, Picture, Stored, TargetImage};
pub use lens::{Distortion, Lens};
pub use n3dv::N3dvWriter;
pub use nerfstudio::NerfstudioWriter;
pub use npz::{npy_f64, read_npy, read_npz_f32, write_npz_f32, NpzArray};
pub use panoptic::{load_panoptic, write_point_cloud as write_panoptic_cloud, PanopticWriter};
pub use split::{distinct_times, pose_cameras, split_views, ViewSplit, Views};

use crate::camera::Camera;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum DataError {
    #[error(transparent)]
    File(#[from] crate::fsutil::FileError),
    #[error("{path}: {problem}")]
    Invalid { path: PathBuf, problem: String },
    #[error("encoding {path}: {source}")]
    Encode {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error(
        "{path}: not a dataset folder: no transforms_train.json (D-NeRF), train_meta.json (Panoptic) transforms.json (nerfstudio), poses_bounds.npy (N3DV), dataset.json + metadata.json (HyperNeRF) or sparse/0/cameras.bin|txt (COLMAP)"
    )]
    UnknownFormat { path: PathBuf },
    #[error("{path}: {} problem(s) with the dataset's files:\n  {}", list.len(), list.join("\n  "))]
    Problems { path: PathBuf, list: Vec<String> },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Split {
    Train,
    Test,
    /// D-NeRF's val split (Panoptic has none).
    Val,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Test => "test",
            Self::Val => "val",
        }
    }
}

#[derive(Clone, Debug)]
pub struct View {
    pub camera: Camera,
    /// Normalised time in [0, 1].
    pub time: f64,
    pub image: PathBuf,
    /// Foreground mask (Panoptic seg/); D-NeRF keeps its mask in the alpha channel.
    pub mask: Option<PathBuf>,
    /// Camera id within the rig (Panoptic) or the frame index (D-NeRF).
    pub camera_id: usize,
    /// The size (width, height) the dataset gives its image and mask files
    /// (Panoptic's `w`/`h`, D-NeRF's first frame); `camera` may be smaller
    /// (`limit_side`).
    pub file_size: (u32, u32),
    /// The image file's lens when it distorts: `camera` is then the pinhole
    /// camera the image is undistorted to when it loads.
    pub lens: Option<Lens>,
}

/// The views of one split at `scale` times their resolution.
pub fn scale_views(views: &mut [View], scale: f64) {
    if scale != 1.0 {
        for v in views {
            v.camera = v.camera.scaled(scale);
        }
    }
}

/// Downscales views whose longest side exceeds `max_side` pixels to it
/// (0: keep every size).
pub fn limit_side(views: &mut [View], max_side: u32) {
    if max_side == 0 {
        return;
    }
    for v in views {
        let side = v.camera.width.max(v.camera.height);
        if side > max_side {
            v.camera = v.camera.scaled(max_side as f64 / side as f64);
        }
    }
}

/// Reads a camera file: `{"width", "height", "fx", "fy", "cx", "cy",
/// "world_to_camera": 4x4 rows}` in OpenCV axes (x right, y down, z forward),
/// pixel centres at (i + 0.5, j + 0.5).
pub fn read_camera(path: &Path) -> Result<Camera, DataError> {
    let v = json::read(path)?;
    let f = json::Fields::new(&v, path, "camera");
    let camera = Camera {
        width: f.u32("width")?,
        height: f.u32("height")?,
        fx: f.f64("fx")?,
        fy: f.f64("fy")?,
        cx: f.f64("cx")?,
        cy: f.f64("cy")?,
        world_to_camera: f.mat4("world_to_camera")?,
    };
    check_camera(&camera, path, "camera")?;
    Ok(camera)
}

/// The camera-file JSON of `read_camera`.
pub fn camera_json(c: &Camera) -> String {
    let rows: Vec<String> = (0..4)
        .map(|r| {
            let row: Vec<String> = (0..4)
                .map(|k| format!("{}", c.world_to_camera.col(k)[r]))
                .collect();
            format!("[{}]", row.join(", "))
        })
        .collect();
    format!(
        "{{\n  \"width\": {}, \"height\": {},\n  \"fx\": {}, \"fy\": {}, \"cx\": {}, \"cy\": {},\n  \"world_to_camera\": [{}]\n}}\n",
        c.width, c.height, c.fx, c.fy, c.cx, c.cy, rows.join(", ")
    )
}

/// The world-to-camera matrix (OpenCV axes) of a camera-to-world matrix in
/// OpenGL / Blender axes (x right, y up, z back), as D-NeRF and nerfstudio
/// give them.
pub fn world_to_camera_from_opengl(c2w_gl: glam::DMat4) -> glam::DMat4 {
    let c2w = c2w_gl * glam::DMat4::from_diagonal(glam::DVec4::new(1.0, -1.0, -1.0, 1.0));
    rigid_inverse(c2w)
}

/// Inverse of a camera-to-world matrix with the last row exactly (0, 0, 0, 1).
pub fn rigid_inverse(m: glam::DMat4) -> glam::DMat4 {
    let mut inv = m.inverse();
    inv.x_axis.w = 0.0;
    inv.y_axis.w = 0.0;
    inv.z_axis.w = 0.0;
    inv.w_axis.w = 1.0;
    inv
}

/// Rejects cameras the rasterizer cannot use, naming where they came from.
pub fn check_camera(c: &Camera, path: &Path, what: &str) -> Result<(), DataError> {
    let bad = |problem: String| DataError::Invalid {
        path: path.into(),
        problem: format!("{what}: {problem}"),
    };
    if c.width == 0 || c.height == 0 || c.width > 16384 || c.height > 16384 {
        return Err(bad(format!(
            "image size {}x{} (1..=16384)",
            c.width, c.height
        )));
    }
    let intrinsics = [c.fx, c.fy, c.cx, c.cy];
    if intrinsics.iter().any(|v| !v.is_finite()) || c.fx <= 0.0 || c.fy <= 0.0 {
        return Err(bad(format!(
            "intrinsics fx {} fy {} cx {} cy {}",
            c.fx, c.fy, c.cx, c.cy
        )));
    }
    // Focal lengths from a hundredth to ten thousand times the image size
    // (fields of view from ~180 degrees to ~0.006); the principal point
    // within ten image sizes of the image.
    let (w, h) = (c.width as f64, c.height as f64);
    let focal_ok = |f: f64, size: f64| (1e-2 * size..=1e4 * size).contains(&f);
    if !focal_ok(c.fx, w) || !focal_ok(c.fy, h) || c.cx.abs() > 10.0 * w || c.cy.abs() > 10.0 * h {
        return Err(bad(format!(
            "intrinsics fx {} fy {} cx {} cy {} are implausible for a {}x{} image",
            c.fx, c.fy, c.cx, c.cy, c.width, c.height
        )));
    }
    let m = c.world_to_camera;
    if !m.is_finite() || (m.row(3) - glam::DVec4::W).abs().max_element() > 1e-6 {
        return Err(bad(
            "world_to_camera is not a finite rigid 4x4 (last row 0 0 0 1)".into(),
        ));
    }
    let r = glam::DMat3::from_mat4(m);
    if ((r * r.transpose()) - glam::DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .any(|v| v.abs() > 1e-3)
    {
        return Err(bad("world_to_camera's rotation is not orthonormal".into()));
    }
    Ok(())
}
