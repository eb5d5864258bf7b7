//! Which layout a dataset folder has, and what it says about the capture
//! beyond its views: one camera or a rig, the background, a box the scene
//! lies in, the initial point cloud and the time it shows.
use super::colmap::{self, colmap_cloud, colmap_cloud_time, load_colmap};
use super::hypernerf::{self, hypernerf_cloud, load_hypernerf};
use super::n3dv::{self, load_n3dv};
use super::nerfstudio::{self, load_nerfstudio, nerfstudio_cloud};
use super::{load_dnerf, load_panoptic, read_npz_f32, DataError, Split, View};
use crate::fsutil::FileError;
use std::path::Path;

/// A dataset's layout on disk (README, "Datasets").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    DNerf,
    Panoptic,
    Nerfstudio,
    Colmap,
    N3dv,
    HyperNerf,
}

impl Format {
    /// The files that define the views (cameras, times, image names), which
    /// a run's fingerprint hashes.
    fn camera_files(self) -> &'static [&'static str] {
        match self {
            Self::DNerf => &[
                "transforms_train.json",
                "transforms_test.json",
                "transforms_val.json",
            ],
            Self::Panoptic => &["train_meta.json", "test_meta.json"],
            Self::Nerfstudio => &[nerfstudio::FILE],
            Self::Colmap => &[
                "sparse/0/cameras.bin",
                "sparse/0/images.bin",
                "sparse/0/cameras.txt",
                "sparse/0/images.txt",
                "sparse/cameras.bin",
                "sparse/images.bin",
                "sparse/cameras.txt",
                "sparse/images.txt",
            ],
            Self::N3dv => &[n3dv::POSES],
            Self::HyperNerf => &[hypernerf::DATASET, hypernerf::METADATA, hypernerf::SCENE],
        }
    }

    /// Whether every timestamp is seen from one pose, when the layout says so
    /// regardless of the data (None: count the views per timestamp).
    fn monocular(self) -> Option<bool> {
        match self {
            Self::DNerf | Self::HyperNerf => Some(true),
            Self::Panoptic | Self::N3dv => Some(false),
            Self::Nerfstudio | Self::Colmap => None,
        }
    }
}

/// What the trainer knows about a capture beyond its views.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capture {
    pub format: Format,
    /// One moving camera: each timestamp seen from one pose.
    pub monocular: bool,
    /// The time the point cloud shows when it is one moment of a rig's
    /// video (Dynamic 3D Gaussians' frame 0, a COLMAP model of one frame);
    /// None: it may serve any time.
    pub cloud_time: Option<f64>,
}

impl Capture {
    /// D-NeRF's capture: one moving camera.
    pub const DNERF: Self = Self {
        format: Format::DNerf,
        monocular: true,
        cloud_time: None,
    };
    /// Dynamic 3D Gaussians' Panoptic capture: a rig.
    pub const PANOPTIC: Self = Self {
        format: Format::Panoptic,
        monocular: false,
        cloud_time: Some(0.0),
    };

    /// Views from in-memory data (the C ABI): a rig (with Panoptic's
    /// defaults) when some timestamp has several views, else D-NeRF's.
    pub fn of_views(views: &[View]) -> Self {
        if is_monocular(views) {
            Self::DNERF
        } else {
            Self::PANOPTIC
        }
    }

    /// The background the images composite over when the config says `auto`
    /// (D-NeRF renders on white).
    pub fn default_background(self) -> [f32; 3] {
        match self.format {
            Format::DNerf => [1.0; 3],
            Format::Panoptic
            | Format::Nerfstudio
            | Format::Colmap
            | Format::N3dv
            | Format::HyperNerf => [0.0; 3],
        }
    }

    /// A box the scene is known to lie in (D-NeRF's, docs/method.md §2), for a random
    /// initialisation; None: the region the cameras look at.
    pub fn scene_box(self) -> Option<([f32; 3], [f32; 3])> {
        match self.format {
            Format::DNerf => Some(([-1.3; 3], [1.3; 3])),
            Format::Panoptic
            | Format::Nerfstudio
            | Format::Colmap
            | Format::N3dv
            | Format::HyperNerf => None,
        }
    }
}

/// Every timestamp seen from one view.
fn is_monocular(views: &[View]) -> bool {
    let mut times: Vec<u64> = views.iter().map(|v| v.time.to_bits()).collect();
    times.sort_unstable();
    let count = times.len();
    times.dedup();
    times.len() == count
}

pub fn detect_format(dir: &Path) -> Result<Format, DataError> {
    if dir.join("transforms_train.json").is_file() {
        Ok(Format::DNerf)
    } else if dir.join("train_meta.json").is_file() {
        Ok(Format::Panoptic)
    } else if dir.join(nerfstudio::FILE).is_file() {
        Ok(Format::Nerfstudio)
    } else if dir.join(hypernerf::DATASET).is_file() && dir.join(hypernerf::METADATA).is_file() {
        Ok(Format::HyperNerf)
    } else if dir.join(n3dv::POSES).is_file() {
        Ok(Format::N3dv)
    } else if colmap::model_dir(dir).is_some() {
        Ok(Format::Colmap)
    } else if !dir.is_dir() {
        Err(FileError {
            path: dir.into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such folder"),
        }
        .into())
    } else {
        Err(DataError::UnknownFormat { path: dir.into() })
    }
}

/// The dataset's layout and what it says about the capture.
pub fn detect(dir: &Path) -> Result<Capture, DataError> {
    let format = detect_format(dir)?;
    let monocular = match format.monocular() {
        Some(m) => m,
        None => is_monocular(&load_views(dir, Split::Train)?),
    };
    let cloud_time = match format {
        Format::Panoptic => Some(0.0),
        Format::Colmap => colmap_cloud_time(dir)?,
        Format::DNerf | Format::Nerfstudio | Format::N3dv | Format::HyperNerf => None,
    };
    Ok(Capture {
        format,
        monocular,
        cloud_time,
    })
}

/// A dataset's fingerprint: a hash (hex) of its camera files, which a run
/// records so that a resume, render or mesh on another dataset is refused
/// while a moved copy is accepted.
pub fn fingerprint(dir: &Path) -> Result<String, DataError> {
    let format = detect_format(dir)?;
    let mut hash = crate::fsutil::FNV_START;
    for name in format.camera_files() {
        let path = dir.join(name);
        if !path.is_file() {
            continue;
        }
        let bytes = std::fs::read(&path).map_err(FileError::at(&path))?;
        hash = crate::fsutil::fnv1a64(hash, name.as_bytes());
        hash = crate::fsutil::fnv1a64(hash, &(bytes.len() as u64).to_le_bytes());
        hash = crate::fsutil::fnv1a64(hash, &bytes);
    }
    Ok(format!("{hash:016x}"))
}

/// The views of one split of a dataset folder of any format.
pub fn load_views(dir: &Path, split: Split) -> Result<Vec<View>, DataError> {
    match detect_format(dir)? {
        Format::DNerf => load_dnerf(dir, split),
        Format::Panoptic => load_panoptic(dir, split),
        Format::Nerfstudio => load_nerfstudio(dir, split),
        Format::Colmap => load_colmap(dir, split),
        Format::N3dv => load_n3dv(dir, split),
        Format::HyperNerf => load_hypernerf(dir, split),
    }
}

/// The dataset's initial point cloud (xyz, rgb in [0, 1]), if it has one.
pub fn point_cloud(dir: &Path, format: Format) -> Result<Option<Vec<[f32; 6]>>, DataError> {
    match format {
        Format::Panoptic => panoptic_cloud(dir),
        Format::Nerfstudio => nerfstudio_cloud(dir),
        Format::Colmap => colmap_cloud(dir),
        Format::HyperNerf => hypernerf_cloud(dir),
        Format::DNerf | Format::N3dv => Ok(None),
    }
}

/// Panoptic's init_pt_cld.npz, N x 7: xyz, rgb, seg.
fn panoptic_cloud(dir: &Path) -> Result<Option<Vec<[f32; 6]>>, DataError> {
    let path = dir.join("init_pt_cld.npz");
    if !path.is_file() {
        return Ok(None);
    }
    let arrays = read_npz_f32(&path)?;
    let a = arrays.first().ok_or_else(|| DataError::Invalid {
        path: path.clone(),
        problem: "no arrays".into(),
    })?;
    if a.shape.len() != 2 || a.shape[1] < 6 {
        return Err(DataError::Invalid {
            path,
            problem: format!(
                "array {} has shape {:?}, N x 7 (xyz, rgb, seg) expected",
                a.name, a.shape
            ),
        });
    }
    let cols = a.shape[1];
    Ok(Some(
        a.data
            .chunks(cols)
            .map(|r| [r[0], r[1], r[2], r[3], r[4], r[5]])
            .collect(),
    ))
}
