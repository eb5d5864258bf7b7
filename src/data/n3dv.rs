//! Neu3D / N3DV (Li et al., "Neural 3D Video Synthesis"; the layout
//! 4DGaussians and most dynamic papers read): `camNN.mp4` videos of a
//! synchronised rig and `poses_bounds.npy`, N x 17 with one row per video in
//! the sorted order of their names: a row-major 3 x 5 [R | t | (h, w, f)]
//! camera-to-world in LLFF axes (down, right, back), then near and far.
//! The principal point is the image centre and fx = fy = f (scaled when the
//! decoded frames are not h x w). cam00, the centre camera, is the test
//! split (the customary held-out camera); the others train. Frames decode
//! once through ffmpeg into `frames/camNN/` beside the videos, or under
//! `$ST2DGS_FRAME_CACHE` when set; frame i of n is at time i / (n - 1).
//! Read by `load_n3dv`, written by `N3dvWriter`.
use super::{
    check_camera, read_npy, rigid_inverse, write_picture, DataError, Picture, Split, Stored, View,
};
use crate::camera::Camera;
use glam::{DMat4, DVec4};
use std::path::{Path, PathBuf};

pub const POSES: &str = "poses_bounds.npy";
const TEST_CAMERA: &str = "cam00";

/// The rig's videos, sorted by name (poses_bounds.npy's row order).
fn videos(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let names = crate::fsutil::sorted_names(dir, |n| n.starts_with("cam") && n.ends_with(".mp4"))?;
    Ok(names.into_iter().map(|n| dir.join(n)).collect())
}

/// Where the frames of `video` are decoded to.
fn frame_folder(dir: &Path, video: &Path) -> PathBuf {
    let name = video.file_stem().unwrap_or_default();
    match std::env::var_os("ST2DGS_FRAME_CACHE") {
        Some(cache) => {
            let absolute = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.into());
            let hash = crate::fsutil::fnv1a64(
                crate::fsutil::FNV_START,
                absolute.to_string_lossy().as_bytes(),
            );
            PathBuf::from(cache)
                .join(format!("n3dv-{hash:016x}"))
                .join(name)
        }
        None => dir.join("frames").join(name),
    }
}

/// The decoded frames of `video` (decoding them when they are not there yet).
fn frames(dir: &Path, video: &Path) -> Result<Vec<PathBuf>, DataError> {
    let folder = frame_folder(dir, video);
    let video_error = |e: crate::video::VideoError| DataError::Invalid {
        path: video.into(),
        problem: e.to_string(),
    };
    if !folder.is_dir() {
        // Minutes for full-size videos, once.
        eprintln!("decoding {} into {}", video.display(), folder.display());
        crate::video::decode_frames(video, &folder).map_err(video_error)?;
    }
    let names = crate::video::frame_names(&folder).map_err(video_error)?;
    Ok(names.into_iter().map(|n| folder.join(n)).collect())
}

/// A camera from a poses_bounds row (17 values) for frames of `size`.
fn camera_of(row: &[f64], size: (u32, u32)) -> Camera {
    let m = |r: usize, c: usize| row[5 * r + c];
    let column = |c: usize| DVec4::new(m(0, c), m(1, c), m(2, c), 0.0);
    // LLFF's (down, right, back) axes as OpenCV's (right, down, forward).
    let c2w = DMat4::from_cols(
        column(1),
        column(0),
        -column(2),
        DVec4::new(m(0, 3), m(1, 3), m(2, 3), 1.0),
    );
    let (w, f) = (m(1, 4), m(2, 4));
    let (width, height) = size;
    let scale = width as f64 / w;
    Camera {
        width,
        height,
        fx: f * scale,
        fy: f * scale,
        cx: 0.5 * width as f64,
        cy: 0.5 * height as f64,
        world_to_camera: rigid_inverse(c2w),
    }
}

/// Reads poses_bounds.npy: one 17-value row per video.
fn poses(dir: &Path, videos: usize) -> Result<Vec<Vec<f64>>, DataError> {
    let path = dir.join(POSES);
    let (shape, data) = read_npy(&path)?;
    let bad = |problem: String| DataError::Invalid {
        path: path.clone(),
        problem,
    };
    if shape.len() != 2 || shape[1] != 17 {
        return Err(bad(format!("shape {shape:?}, N x 17 expected")));
    }
    if shape[0] != videos {
        return Err(bad(format!(
            "{} camera rows, but the folder has {videos} camNN.mp4 videos",
            shape[0]
        )));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!(
            "row {}: value {} is not finite",
            i / 17,
            i % 17
        )));
    }
    Ok(data.chunks(17).map(<[f64]>::to_vec).collect())
}

pub fn load_n3dv(dir: &Path, split: Split) -> Result<Vec<View>, DataError> {
    let videos = videos(dir)?;
    let rows = poses(dir, videos.len())?;
    let path = dir.join(POSES);
    // Every camera's frames (videos may differ by a frame or two at the
    // end: the rig's moments are the frames all of them have).
    let all: Vec<Vec<PathBuf>> = videos
        .iter()
        .map(|v| frames(dir, v))
        .collect::<Result<_, _>>()?;
    let count = all.iter().map(Vec::len).min().unwrap_or(0);
    let last = (count.max(2) - 1) as f64;
    let mut views = Vec::new();
    for (id, ((video, row), frames)) in videos.iter().zip(&rows).zip(all).enumerate() {
        let is_test = video.file_stem().is_some_and(|s| s == TEST_CAMERA);
        let wanted = match split {
            Split::Train => !is_test,
            Split::Test => is_test,
            Split::Val => false,
        };
        if !wanted {
            continue;
        }
        let size = image::image_dimensions(&frames[0]).map_err(|e| DataError::Invalid {
            path: frames[0].clone(),
            problem: format!("cannot read the frame size: {e}"),
        })?;
        let (w, h) = (row[9], row[4]);
        if ((size.0 as f64 / w) - (size.1 as f64 / h)).abs() > 0.01 {
            return Err(DataError::Invalid {
                path: path.clone(),
                problem: format!(
                    "row {id}: hwf gives {w}x{h} images, {} decodes to {}x{}, another aspect ratio",
                    video.display(),
                    size.0,
                    size.1
                ),
            });
        }
        let camera = camera_of(row, size);
        check_camera(&camera, &path, &format!("row {id}"))?;
        for (i, frame) in frames.into_iter().take(count).enumerate() {
            views.push(View {
                camera: camera.clone(),
                time: i as f64 / last,
                image: frame,
                mask: None,
                camera_id: id,
                file_size: size,
                lens: None,
            });
        }
    }
    Ok(views)
}

/// Writes a rig as `load_n3dv` reads it: one camera after another, its
/// frames staged as PNGs and encoded losslessly into `cam<NN>.mp4` (ffmpeg),
/// then poses_bounds.npy. The first camera written is cam00, the test one.
pub struct N3dvWriter {
    dir: PathBuf,
    /// The depth bounds every row records.
    near_far: [f64; 2],
    /// One poses_bounds row per camera finished.
    rows: Vec<f64>,
}

impl N3dvWriter {
    pub fn new(dir: &Path, near_far: [f64; 2]) -> Self {
        Self {
            dir: dir.into(),
            near_far,
            rows: Vec::new(),
        }
    }

    fn staging(&self) -> PathBuf {
        self.dir.join(".frames").join(self.camera_name())
    }

    fn camera_name(&self) -> String {
        format!("cam{:02}", self.rows.len() / 17)
    }

    /// Frame `frame` of the current camera; where `load_n3dv` decodes it to
    /// (without a frame cache), relative to the dataset.
    pub fn add_frame(&mut self, frame: usize, image: Picture) -> Result<String, DataError> {
        let name = format!("{frame:05}.png");
        write_picture(&self.staging().join(&name), image, Stored::RgbaPng)?;
        Ok(format!("frames/{}/{name}", self.camera_name()))
    }

    /// Encodes the current camera's frames into its video, with `camera`'s
    /// pose and intrinsics for its row; the next frames are the next camera's.
    pub fn finish_camera(&mut self, camera: &Camera) -> Result<(), DataError> {
        let video = self.dir.join(format!("{}.mp4", self.camera_name()));
        crate::video::encode_lossless(&self.staging(), 30, &video).map_err(|e| {
            DataError::Invalid {
                path: video.clone(),
                problem: e.to_string(),
            }
        })?;
        self.rows.extend(llff_row(camera, self.near_far));
        Ok(())
    }

    /// Writes poses_bounds.npy and removes the staged frames; the files
    /// written.
    pub fn finish(self) -> Result<usize, DataError> {
        let staging = self.dir.join(".frames");
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(crate::fsutil::FileError::at(&staging))?;
        }
        let cameras = self.rows.len() / 17;
        let npy = super::npy_f64(&self.rows, cameras, 17);
        crate::fsutil::write_file(&self.dir.join(POSES), &npy)?;
        Ok(cameras + 1)
    }
}

/// A poses_bounds row (`camera_of`'s inverse): the camera-to-world in LLFF
/// axes (down, right, back), row-major 3 x 5 with (h, w, f) last, then near
/// and far.
fn llff_row(c: &Camera, [near, far]: [f64; 2]) -> [f64; 17] {
    let m = c.camera_to_world();
    let (right, down, forward, t) = (m.x_axis, m.y_axis, m.z_axis, m.w_axis);
    let hwf = [c.height as f64, c.width as f64, c.fx];
    let mut row = [0.0; 17];
    for r in 0..3 {
        row[5 * r..5 * r + 5].copy_from_slice(&[down[r], right[r], -forward[r], t[r], hwf[r]]);
    }
    row[15] = near;
    row[16] = far;
    row
}
