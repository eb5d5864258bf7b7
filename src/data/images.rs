//! Training images: decoded in parallel, kept as RGBA8 (the mask in alpha),
//! turned into f32 planes (RGB composited on the background, then the mask)
//! when a step uploads one.
use super::{DataError, View};
use image::imageops::FilterType;
use rayon::prelude::*;
use std::path::Path;

/// One decoded view: RGBA8 row-major; alpha is the foreground mask (D-NeRF's
/// alpha channel, Panoptic's seg/ image, or opaque when there is none).
#[derive(Clone, Debug)]
pub struct TargetImage {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
    /// Whether alpha came from a real mask.
    pub has_mask: bool,
}

impl TargetImage {
    /// Four planes: RGB composited over `background` by the mask, then the mask.
    pub fn planes(&self, background: [f32; 3]) -> Vec<f32> {
        let n = (self.width * self.height) as usize;
        let mut out = vec![0.0f32; 4 * n];
        for p in 0..n {
            let a = self.rgba[4 * p + 3] as f32 / 255.0;
            for c in 0..3 {
                let v = self.rgba[4 * p + c] as f32 / 255.0;
                out[c * n + p] = v * a + background[c] * (1.0 - a);
            }
            out[3 * n + p] = a;
        }
        out
    }
}

fn decode(path: &Path) -> Result<image::DynamicImage, DataError> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.into(),
        source,
    })?;
    image::load_from_memory(&bytes).map_err(|e| DataError::Invalid {
        path: path.into(),
        problem: format!("cannot decode the image: {e}"),
    })
}

/// Decodes one view at the size of its camera (resampling when the file's
/// size differs by a scale factor).
pub fn load_image(view: &View) -> Result<TargetImage, DataError> {
    let (w, h) = (view.camera.width, view.camera.height);
    let img = decode(&view.image)?;
    let has_alpha = img.color().has_alpha();
    let mut rgba = img.to_rgba8();
    if (rgba.width(), rgba.height()) != (w, h) {
        rgba = image::imageops::resize(&rgba, w, h, FilterType::Triangle);
    }
    let mut has_mask = has_alpha;
    if let Some(mask_path) = &view.mask {
        let mut mask = decode(mask_path)?.to_luma8();
        if (mask.width(), mask.height()) != (w, h) {
            mask = image::imageops::resize(&mask, w, h, FilterType::Triangle);
        }
        for (px, m) in rgba.pixels_mut().zip(mask.pixels()) {
            px.0[3] = m.0[0];
        }
        has_mask = true;
    }
    Ok(TargetImage {
        width: w,
        height: h,
        rgba: rgba.into_raw(),
        has_mask,
    })
}

/// Decodes every view in parallel; the first failure names its file.
pub fn load_images(views: &[View]) -> Result<Vec<TargetImage>, DataError> {
    views.par_iter().map(load_image).collect()
}
