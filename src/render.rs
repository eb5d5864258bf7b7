//! Turning rasterizer output planes into image files: RGB and alpha PNGs, a
//! normal PNG, depth as a 16-bit PNG plus raw little-endian f32, and a JSON
//! description of what was written.
use crate::fsutil::{write_atomic, FileError};
use crate::gpu::GpuError;
use crate::splat::channel;
use image::{ImageBuffer, Luma, Rgb};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Rendering or writing the results failed.
#[derive(Debug, Error)]
pub enum RenderError {
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    File(#[from] FileError),
    #[error("encoding a PNG: {0}")]
    Png(#[from] image::ImageError),
}

/// A background colour that is not black, white or "r,g,b" in [0, 1].
#[derive(Debug, Error)]
#[error("--background {spec:?}: {problem}")]
pub struct BadColour {
    pub spec: String,
    pub problem: &'static str,
}

/// Which depth the depth images hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DepthKind {
    /// Depth of the surfel where transmittance crosses 0.5 (bounded scenes).
    Median,
    /// Sum w·z / alpha.
    Expected,
}

/// One rendered view: the rasterizer's planes (`channel::ALL` x H x W).
pub struct RenderedImage<'a> {
    pub width: u32,
    pub height: u32,
    pub maps: &'a [f32],
}

impl RenderedImage<'_> {
    pub fn plane(&self, c: usize) -> &[f32] {
        let n = (self.width * self.height) as usize;
        &self.maps[c * n..(c + 1) * n]
    }

    /// Per-pixel depth (0 where nothing was hit).
    pub fn depth(&self, kind: DepthKind) -> Vec<f32> {
        match kind {
            DepthKind::Median => self.plane(channel::MEDIAN_DEPTH).to_vec(),
            DepthKind::Expected => self
                .plane(channel::DEPTH)
                .iter()
                .zip(self.plane(channel::ALPHA))
                .map(|(d, a)| if *a > 1e-6 { d / a } else { 0.0 })
                .collect(),
        }
    }

    pub fn rgb8(&self) -> Vec<u8> {
        let n = (self.width * self.height) as usize;
        let (r, g, b) = (self.plane(0), self.plane(1), self.plane(2));
        (0..n).flat_map(|i| [r[i], g[i], b[i]]).map(to_u8).collect()
    }

    pub fn alpha8(&self) -> Vec<u8> {
        self.plane(channel::ALPHA)
            .iter()
            .map(|&a| to_u8(a))
            .collect()
    }

    /// View-space normals n as (n + 1) / 2, normalised, RGB8.
    pub fn normal8(&self) -> Vec<u8> {
        let n = (self.width * self.height) as usize;
        (0..n)
            .flat_map(|i| {
                let v = [0, 1, 2].map(|c| self.plane(channel::NORMAL + c)[i]);
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
                v.map(|x| to_u8(0.5 * (x / len) + 0.5))
            })
            .collect()
    }

    /// Depth as colours, RGB8: near yellow through red to far blue over the
    /// image's depth range, black where nothing was hit.
    pub fn depth_colours(&self, kind: DepthKind) -> Vec<u8> {
        let d = self.depth(kind);
        let hit = || d.iter().copied().filter(|&z| z > 0.0);
        let (near, far) = (hit().fold(f32::MAX, f32::min), hit().fold(0.0f32, f32::max));
        let span = (far - near).max(1e-12);
        d.iter()
            .flat_map(|&z| {
                if z <= 0.0 {
                    return [0, 0, 0];
                }
                let f = (z - near) / span;
                let ramp = |a: f32, b: f32, c: f32| {
                    to_u8(if f < 0.5 {
                        a + (b - a) * 2.0 * f
                    } else {
                        b + (c - b) * (2.0 * f - 1.0)
                    })
                };
                [
                    ramp(1.0, 0.85, 0.1),
                    ramp(0.95, 0.2, 0.25),
                    ramp(0.3, 0.3, 0.8),
                ]
            })
            .collect()
    }
}

/// A value in [0, 1] (clamped) as a byte.
pub(crate) fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

fn png_bytes<P: image::Pixel<Subpixel = S> + image::PixelWithColorType, S: image::Primitive>(
    img: ImageBuffer<P, Vec<S>>,
) -> Result<Vec<u8>, RenderError>
where
    [S]: image::EncodableLayout,
{
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)?;
    Ok(out.into_inner())
}

/// Writes `<prefix>rgb.png`, `alpha.png`, `normal.png` (view-space normal n
/// as (n + 1) / 2, normalised), `depth.png` (16 bit, depth / depth_max ·
/// 65535), `depth.f32` (raw little-endian, row-major) and `render.json`.
pub fn write_images(
    dir: &Path,
    prefix: &str,
    img: &RenderedImage,
    depth: DepthKind,
) -> Result<Vec<PathBuf>, RenderError> {
    std::fs::create_dir_all(dir).map_err(FileError::at(dir))?;
    let (w, h) = (img.width, img.height);
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: Vec<u8>| -> Result<(), RenderError> {
        let path = dir.join(format!("{prefix}{name}"));
        write_atomic(&path, &bytes).map_err(FileError::at(&path))?;
        written.push(path);
        Ok(())
    };
    let rgb = ImageBuffer::<Rgb<u8>, _>::from_raw(w, h, img.rgb8()).unwrap();
    put("rgb.png", png_bytes(rgb)?)?;
    put(
        "alpha.png",
        png_bytes(ImageBuffer::<Luma<u8>, _>::from_raw(w, h, img.alpha8()).unwrap())?,
    )?;
    put(
        "normal.png",
        png_bytes(ImageBuffer::<Rgb<u8>, _>::from_raw(w, h, img.normal8()).unwrap())?,
    )?;
    let d = img.depth(depth);
    let max = d.iter().cloned().fold(0.0f32, f32::max).max(1e-12);
    let d16: Vec<u16> = d
        .iter()
        .map(|&z| (z / max * 65535.0).round().clamp(0.0, 65535.0) as u16)
        .collect();
    put(
        "depth.png",
        png_bytes(ImageBuffer::<Luma<u16>, _>::from_raw(w, h, d16).unwrap())?,
    )?;
    put(
        "depth.f32",
        d.iter().flat_map(|z| z.to_le_bytes()).collect(),
    )?;
    let json = format!(
        "{{\"width\": {w}, \"height\": {h}, \"depth\": \"{}\", \"depth_png_scale\": {}, \"normals\": \"view space (OpenCV camera axes), normalised, stored as (n + 1) / 2\"}}\n",
        if depth == DepthKind::Median { "median" } else { "expected" },
        max / 65535.0
    );
    put("render.json", json.into_bytes())?;
    Ok(written)
}

/// `--background`: black, white or r,g,b in [0, 1].
pub fn parse_colour(s: &str) -> Result<[f32; 3], BadColour> {
    let bad = |problem| BadColour {
        spec: s.into(),
        problem,
    };
    match s {
        "black" => Ok([0.0; 3]),
        "white" => Ok([1.0; 3]),
        _ => {
            let v: Vec<f32> = s
                .split(',')
                .map(|x| x.trim().parse::<f32>())
                .collect::<Result<_, _>>()
                .map_err(|_| bad("black, white or r,g,b"))?;
            match v.as_slice() {
                [r, g, b] if v.iter().all(|x| (0.0..=1.0).contains(x)) => Ok([*r, *g, *b]),
                _ => Err(bad("three values in [0, 1]")),
            }
        }
    }
}
