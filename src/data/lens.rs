//! Lens distortion, removed once when an image is loaded: a view whose
//! image was taken through a distorting lens trains on a pinhole camera of
//! the same size and principal point, its focal length scaled so that every
//! pixel of the undistorted image has a source in the original.
//! Models (normalised image coordinates x, y; r² = x² + y²), as OpenCV and
//! COLMAP define them:
//! - radial-tangential (OPENCV, FULL_OPENCV without k4..k6, Nerfies):
//!   x' = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²),
//!   y' = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y;
//! - fisheye (OPENCV_FISHEYE): θ = atan r,
//!   θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸), (x', y') = (θd / r) (x, y).
use crate::camera::Camera;
use image::RgbaImage;
use rayon::prelude::*;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distortion {
    RadialTangential { k: [f64; 3], p: [f64; 2] },
    Fisheye { k: [f64; 4] },
}

impl Distortion {
    /// None when every coefficient is zero (a pinhole).
    pub fn nonzero(self) -> Option<Self> {
        let zero = match self {
            Self::RadialTangential { k, p } => k.iter().chain(&p).all(|&c| c == 0.0),
            Self::Fisheye { k } => k.iter().all(|&c| c == 0.0),
        };
        (!zero).then_some(self)
    }

    /// Where the lens moves the normalised point (x, y).
    pub fn distort(self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        match self {
            Self::RadialTangential { k, p } => {
                let radial = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2]));
                (
                    x * radial + 2.0 * p[0] * x * y + p[1] * (r2 + 2.0 * x * x),
                    y * radial + p[0] * (r2 + 2.0 * y * y) + 2.0 * p[1] * x * y,
                )
            }
            Self::Fisheye { k } => {
                let r = r2.sqrt();
                if r < 1e-12 {
                    return (x, y);
                }
                let t = r.atan();
                let t2 = t * t;
                let td = t * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                (x * td / r, y * td / r)
            }
        }
    }
}

impl Distortion {
    /// The normalised point the lens moves to (xd, yd): Newton's method on
    /// `distort` from (xd, yd), with a finite-difference Jacobian.
    pub fn undistort(self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let (fx, fy) = self.distort(x, y);
            let (rx, ry) = (fx - xd, fy - yd);
            if rx.abs().max(ry.abs()) < 1e-14 {
                break;
            }
            let e = 1e-7;
            let (ax, ay) = self.distort(x + e, y);
            let (bx, by) = self.distort(x, y + e);
            let (j00, j10, j01, j11) = ((ax - fx) / e, (ay - fy) / e, (bx - fx) / e, (by - fy) / e);
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (j11 * rx - j01 * ry) / det;
            y -= (-j10 * rx + j00 * ry) / det;
        }
        (x, y)
    }
}

/// An image file's camera when its lens distorts: the intrinsics of the
/// file's pixels and the distortion.
#[derive(Clone, Debug, PartialEq)]
pub struct Lens {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
}

impl Lens {
    /// OpenCV's OPENCV model parameters (fx, fy, cx, cy, k1, k2, p1, p2), as
    /// COLMAP and nerfstudio store them; None for a lens they cannot hold
    /// (fisheye, or a third radial term).
    pub fn opencv(&self) -> Option<[f64; 8]> {
        match self.distortion {
            Distortion::RadialTangential { k, p } if k[2] == 0.0 => {
                Some([self.fx, self.fy, self.cx, self.cy, k[0], k[1], p[0], p[1]])
            }
            _ => None,
        }
    }

    /// The pixel of the distorted image that shows what `pinhole` sees at
    /// pixel coordinates (u, v).
    fn source(&self, pinhole: &Camera, u: f64, v: f64) -> (f64, f64) {
        let (x, y) = ((u - pinhole.cx) / pinhole.fx, (v - pinhole.cy) / pinhole.fy);
        let (xd, yd) = self.distortion.distort(x, y);
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// The pinhole camera this lens's `width` x `height` images undistort
    /// to: the same pose, size and principal point, with the focal length
    /// scaled (by the smallest factor in 1/8..8, to 1e-4) so that the
    /// border of the undistorted image maps inside the original.
    pub fn undistorted(&self, width: u32, height: u32, world_to_camera: glam::DMat4) -> Camera {
        let at_scale = |s: f64| Camera {
            width,
            height,
            fx: self.fx * s,
            fy: self.fy * s,
            cx: self.cx,
            cy: self.cy,
            world_to_camera,
        };
        let (w, h) = (width as f64, height as f64);
        let inside = |c: &Camera| {
            let steps = 64;
            (0..=steps).all(|i| {
                let f = i as f64 / steps as f64;
                [(f * w, 0.0), (f * w, h), (0.0, f * h), (w, f * h)]
                    .iter()
                    .all(|&(u, v)| {
                        let (su, sv) = self.source(c, u, v);
                        let inward =
                            self.source(c, c.cx + 0.99 * (u - c.cx), c.cy + 0.99 * (v - c.cy));
                        // Past the radius where the lens folds back, the
                        // border would map inside again.
                        let outward = (su - self.cx).hypot(sv - self.cy)
                            > (inward.0 - self.cx).hypot(inward.1 - self.cy);
                        outward && (-0.5..=w + 0.5).contains(&su) && (-0.5..=h + 0.5).contains(&sv)
                    })
            })
        };
        // The scale where the border first fits, by bisection in log scale.
        let (mut lo, mut hi) = (0.125f64, 8.0f64);
        if inside(&at_scale(lo)) {
            return at_scale(lo);
        }
        while hi / lo > 1.0 + 1e-4 {
            let mid = (lo * hi).sqrt();
            if inside(&at_scale(mid)) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        at_scale(hi)
    }

    /// `image` (taken through this lens) resampled bilinearly to what the
    /// pinhole camera `pinhole` of the same size sees.
    pub fn undistort(&self, image: &RgbaImage, pinhole: &Camera) -> RgbaImage {
        let (w, h) = image.dimensions();
        let mut out = vec![0u8; 4 * (w * h) as usize];
        out.par_chunks_mut(4 * w as usize)
            .enumerate()
            .for_each(|(j, row)| {
                for i in 0..w as usize {
                    let (su, sv) = self.source(pinhole, i as f64 + 0.5, j as f64 + 0.5);
                    let px = bilinear(image, su - 0.5, sv - 0.5);
                    row[4 * i..4 * i + 4].copy_from_slice(&px);
                }
            });
        RgbaImage::from_raw(w, h, out).expect("w x h RGBA pixels")
    }
}

/// The camera a view trains on and the lens to undistort its image with:
/// a `width` x `height` image file with intrinsics `[fx, fy, cx, cy]` and
/// `distortion` (None or all zero: a pinhole, used as it is).
pub fn pinhole_for(
    width: u32,
    height: u32,
    intrinsics: [f64; 4],
    distortion: Option<Distortion>,
    world_to_camera: glam::DMat4,
) -> (Camera, Option<Lens>) {
    let [fx, fy, cx, cy] = intrinsics;
    match distortion.and_then(Distortion::nonzero) {
        None => (
            Camera {
                width,
                height,
                fx,
                fy,
                cx,
                cy,
                world_to_camera,
            },
            None,
        ),
        Some(distortion) => {
            let lens = Lens {
                fx,
                fy,
                cx,
                cy,
                distortion,
            };
            (lens.undistorted(width, height, world_to_camera), Some(lens))
        }
    }
}

/// The image at continuous pixel index (x, y) (pixel centres at integers),
/// edges clamped.
fn bilinear(image: &RgbaImage, x: f64, y: f64) -> [u8; 4] {
    let (w, h) = image.dimensions();
    let clamp = |v: f64, n: u32| v.clamp(0.0, (n - 1) as f64);
    let (x, y) = (clamp(x, w), clamp(y, h));
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let mut px = [0u8; 4];
    for (c, out) in px.iter_mut().enumerate() {
        let at = |x: u32, y: u32| image.get_pixel(x, y).0[c] as f64;
        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
        *out = (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8;
    }
    px
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat4, DVec3};

    /// A smooth pattern over the camera's normalised coordinates: what a
    /// plane at depth 1 in front of the camera shows.
    fn pattern(x: f64, y: f64) -> [u8; 4] {
        let v = |f: f64| (127.5 + 120.0 * f.sin()).round() as u8;
        [v(9.0 * x), v(7.0 * y), v(5.0 * (x + y)), 255]
    }

    /// The image a lens sees of `pattern`.
    fn photograph(lens: &Lens, w: u32, h: u32) -> RgbaImage {
        RgbaImage::from_fn(w, h, |i, j| {
            let (x, y) = lens.distortion.undistort(
                (i as f64 + 0.5 - lens.cx) / lens.fx,
                (j as f64 + 0.5 - lens.cy) / lens.fy,
            );
            image::Rgba(pattern(x, y))
        })
    }

    fn check_undistortion(distortion: Distortion) {
        let (w, h) = (160, 120);
        let lens = Lens {
            fx: 150.0,
            fy: 152.0,
            cx: 81.0,
            cy: 59.5,
            distortion,
        };
        let pose = DMat4::look_at_rh(DVec3::ZERO, DVec3::Z, -DVec3::Y);
        let pinhole = lens.undistorted(w, h, pose);
        assert!(pinhole.fx >= lens.fx * 0.125 && pinhole.world_to_camera == pose);
        let undistorted = lens.undistort(&photograph(&lens, w, h), &pinhole);
        // Against the pattern as the pinhole camera projects it.
        let mut worst = 0i32;
        for j in 2..h - 2 {
            for i in 2..w - 2 {
                let (x, y) = (
                    (i as f64 + 0.5 - pinhole.cx) / pinhole.fx,
                    (j as f64 + 0.5 - pinhole.cy) / pinhole.fy,
                );
                let want = pattern(x, y);
                let got = undistorted.get_pixel(i, j).0;
                for c in 0..3 {
                    worst = worst.max((want[c] as i32 - got[c] as i32).abs());
                }
            }
        }
        // Bilinear resampling of a pattern with ~10-pixel periods.
        assert!(worst <= 12, "{distortion:?}: worst channel error {worst}");
    }

    #[test]
    fn undistorted_images_match_the_pinhole_projection() {
        check_undistortion(Distortion::RadialTangential {
            k: [-0.12, 0.03, 0.0],
            p: [0.002, -0.001],
        });
        check_undistortion(Distortion::RadialTangential {
            k: [0.08, 0.0, 0.0],
            p: [0.0, 0.0],
        });
        check_undistortion(Distortion::Fisheye {
            k: [0.05, -0.01, 0.002, 0.0],
        });
    }

    #[test]
    fn the_border_of_the_undistorted_image_has_a_source() {
        let lens = Lens {
            fx: 100.0,
            fy: 100.0,
            cx: 50.0,
            cy: 40.0,
            distortion: Distortion::RadialTangential {
                k: [-0.3, 0.1, 0.0],
                p: [0.0, 0.0],
            },
        };
        let c = lens.undistorted(100, 80, DMat4::IDENTITY);
        // Barrel distortion: the pinhole keeps a wider view (a shorter
        // focal length), until a point of its border maps onto the
        // original's border.
        assert!(c.fx < lens.fx, "{}", c.fx);
        let mut nearest = f64::MAX;
        for i in 0..=100 {
            let f = i as f64 / 100.0;
            for (u, v) in [
                (f * 100.0, 0.0),
                (f * 100.0, 80.0),
                (0.0, f * 80.0),
                (100.0, f * 80.0),
            ] {
                let (su, sv) = lens.source(&c, u, v);
                assert!((-0.5..=100.5).contains(&su) && (-0.5..=80.5).contains(&sv));
                nearest = nearest.min((su + 0.5).min(100.5 - su).min(sv + 0.5).min(80.5 - sv));
            }
        }
        assert!(nearest < 0.1, "{nearest}");
        let pinhole = Distortion::Fisheye { k: [0.0; 4] };
        assert_eq!(pinhole.nonzero(), None);
        let (x, y) = lens.distortion.undistort(0.31, -0.22);
        let (xd, yd) = lens.distortion.distort(x, y);
        assert!((xd - 0.31).abs() < 1e-12 && (yd + 0.22).abs() < 1e-12);
    }
}
