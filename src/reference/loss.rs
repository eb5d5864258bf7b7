//! f64 oracles of the training losses (docs/method.md §2) and their image gradients.
//! Planes are row-major H x W; RGB images are three planes.
use crate::camera::Camera;
use crate::metrics::blur;

const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// 0.8·L1 + 0.2·(1 - SSIM), means over all 3·H·W values, and dL/d(render).
pub fn photometric(
    render: &[f64],
    target: &[f64],
    w: usize,
    h: usize,
    ssim_weight: f64,
) -> (f64, Vec<f64>) {
    let n = w * h;
    let count = (3 * n) as f64;
    let mut loss = 0.0;
    let mut grad = vec![0.0; 3 * n];
    for c in 0..3 {
        let x = &render[c * n..(c + 1) * n];
        let y = &target[c * n..(c + 1) * n];
        let mul = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).collect::<Vec<f64>>();
        let (mx, my) = (blur(x, w, h), blur(y, w, h));
        let (exx, eyy, exy) = (
            blur(&mul(x, x), w, h),
            blur(&mul(y, y), w, h),
            blur(&mul(x, y), w, h),
        );
        let (mut a, mut b, mut cc) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for p in 0..n {
            let (sxx, syy, sxy) = (
                exx[p] - mx[p] * mx[p],
                eyy[p] - my[p] * my[p],
                exy[p] - mx[p] * my[p],
            );
            let (a1, a2) = (2.0 * mx[p] * my[p] + C1, 2.0 * sxy + C2);
            let (b1, b2) = (mx[p] * mx[p] + my[p] * my[p] + C1, sxx + syy + C2);
            let s = a1 * a2 / (b1 * b2);
            loss +=
                ssim_weight * (1.0 - s) / count + (1.0 - ssim_weight) * (x[p] - y[p]).abs() / count;
            // dS/dμx, dS/dExx, dS/dExy (σ's derived from them), times dL/dS.
            let v = -ssim_weight / count;
            a[p] = v
                * (2.0 * my[p] * (a2 - a1) / (b1 * b2) - 2.0 * mx[p] * s / b1
                    + 2.0 * mx[p] * s / b2);
            b[p] = v * (-s / b2);
            cc[p] = v * (2.0 * a1 / (b1 * b2));
        }
        let (ba, bb, bc) = (blur(&a, w, h), blur(&b, w, h), blur(&cc, w, h));
        for p in 0..n {
            let l1 =
                (1.0 - ssim_weight) * (x[p] - y[p]).signum() * ((x[p] - y[p]) != 0.0) as u8 as f64
                    / count;
            grad[c * n + p] = l1 + ba[p] + 2.0 * x[p] * bb[p] + y[p] * bc[p];
        }
    }
    (loss, grad)
}

/// Mean |alpha - mask| and its gradient.
pub fn mask_loss(alpha: &[f64], mask: &[f64]) -> (f64, Vec<f64>) {
    let n = alpha.len() as f64;
    let loss = alpha
        .iter()
        .zip(mask)
        .map(|(a, m)| (a - m).abs())
        .sum::<f64>()
        / n;
    let grad = alpha
        .iter()
        .zip(mask)
        .map(|(a, m)| (a - m).signum() * ((a - m) != 0.0) as u8 as f64 / n)
        .collect();
    (loss, grad)
}

/// View-space ray direction through pixel centre (x, y), z = 1.
fn ray(cam: &Camera, x: usize, y: usize) -> [f64; 3] {
    [
        (x as f64 + 0.5 - cam.cx) / cam.fx,
        (y as f64 + 0.5 - cam.cy) / cam.fy,
        1.0,
    ]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Normal from depth at an interior pixel: -normalize(dx × dy) of the
/// back-projected points (facing the camera), with its pieces.
fn depth_normal(
    cam: &Camera,
    depth: &[f64],
    x: usize,
    y: usize,
) -> ([f64; 3], [f64; 3], [f64; 3], f64) {
    let w = cam.width as usize;
    let point = |x: usize, y: usize| ray(cam, x, y).map(|r| r * depth[y * w + x]);
    let dx = sub(point(x + 1, y), point(x - 1, y));
    let dy = sub(point(x, y + 1), point(x, y - 1));
    let c = cross(dx, dy);
    let len = dot(c, c).sqrt();
    (c.map(|v| -v / len.max(1e-20)), dx, dy, len)
}

/// Normal consistency, docs/method.md §2: mean over pixels of 1 - N·(n_d·alpha), N the
/// rendered (view-space, unnormalised) normal, n_d the normal of the depth
/// map (zero on the border), alpha detached. Returns the loss and dL/dN
/// (3 planes) and dL/d(depth).
pub fn normal_consistency(
    cam: &Camera,
    normal: &[f64],
    depth: &[f64],
    alpha: &[f64],
) -> (f64, Vec<f64>, Vec<f64>) {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let n = w * h;
    let mut loss = 0.0;
    let mut v_normal = vec![0.0; 3 * n];
    let mut v_depth = vec![0.0; n];
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let nr = [normal[p], normal[n + p], normal[2 * n + p]];
            if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
                loss += 1.0 / n as f64;
                continue;
            }
            let (nd, dx, dy, len) = depth_normal(cam, depth, x, y);
            loss += (1.0 - alpha[p] * dot(nr, nd)) / n as f64;
            for c in 0..3 {
                v_normal[c * n + p] = -alpha[p] * nd[c] / n as f64;
            }
            if len <= 1e-20 {
                continue;
            }
            // dL/dnd = -alpha N / n; nd = -c/|c| → dL/dc = -(g - nd(nd·g))... with the sign.
            let g = nr.map(|v| -alpha[p] * v / n as f64);
            let u = nd.map(|v| -v); // c/|c|
            let gu = dot(g, u);
            let v_c = [0, 1, 2].map(|k| -(g[k] - u[k] * gu) / len);
            let v_dx = cross(dy, v_c);
            let v_dy = cross(v_c, dx);
            let mut add = |xx: usize, yy: usize, v: [f64; 3], sign: f64| {
                v_depth[yy * w + xx] += sign * dot(v, ray(cam, xx, yy));
            };
            add(x + 1, y, v_dx, 1.0);
            add(x - 1, y, v_dx, -1.0);
            add(x, y + 1, v_dy, 1.0);
            add(x, y - 1, v_dy, -1.0);
        }
    }
    (loss, v_normal, v_depth)
}
