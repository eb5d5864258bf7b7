// Surfel maths shared by the raster kernels (docs/method.md §1, 2DGS). Mirrors
// src/splat/mod.rs (constants) and src/reference/raster.rs (formulas).
#ifndef SURFEL_GLSL
#define SURFEL_GLSL

const uint TILE = 16u;
const float NEAR_PLANE = 0.2;
const float FAR_PLANE = 100.0;
const float ALPHA_MIN = 1.0 / 255.0;
const float ALPHA_MAX = 0.99;
const float T_MIN = 1e-4;
const float CUTOFF = 3.0;
const float LOWPASS = 2.0;
const float FILTER_SIZE = 0.707106;

// Depth of a surfel at a pixel: where the ray meets the surfel's plane when
// the surfel term wins the low-pass min (`surfel_branch`), else the centre's
// depth. In the low-pass branch the surfel is drawn as a screen-space blob
// about its centre; the plane's intersection there lies off the surfel (a
// sub-pixel or edge-on surfel: ill-conditioned, arbitrarily far), and that
// depth would drive the median depth and the distortion.
float hit_depth(vec2 uv, vec3 tw, bool surfel_branch) {
    return surfel_branch ? uv.x * tw.x + uv.y * tw.y + tw.z : tw.z;
}

// Output planes (src/splat/mod.rs `channel`): `maps` is [ALL = 14, H, W] planar,
// plane k of pixel (x, y) at k * H*W + y * W + x; `v_maps` holds the first 10.
const uint CH_RED = 0u;
const uint CH_ALPHA = 3u;
const uint CH_DEPTH = 4u;
const uint CH_MEDIAN_DEPTH = 5u;
const uint CH_NORMAL = 6u;
const uint CH_DISTORTION = 9u;
const uint CH_FINAL_T = 10u;
const uint CH_M1 = 11u;
const uint CH_M2 = 12u;
const uint CH_M_SHIFT = 13u;

// What preprocess hands the rasterizer, per surfel (80 bytes = 20 floats:
// src/splat/raster.rs PROJECTED_FLOATS). Tu, Tv map to pixels (pixel centres
// at integers), Tw to camera depth.
struct Projected {
    vec4 tu_cx;         // row Tu of the ray-splat transform, 2D centre x (pixels)
    vec4 tv_cy;         // row Tv, 2D centre y (pixels)
    vec4 tw_opacity;    // row Tw (camera depth row), opacity (activated)
    vec4 color_radius;  // RGB, screen radius in pixels
    vec4 normal_depth;  // view-space normal facing the camera, camera z of the centre
};

// The raster backward's per-surfel gradient record in `v_projected`
// (V_PROJECTED floats per surfel, zeroed by the host, summed over pixels with
// float atomics by raster/backward.comp, read by raster/preprocess_backward.comp;
// host: src/splat/raster.rs V_PROJECTED). Offsets of its fields:
const uint VP_TU = 0u;        // dL/dTu, 3 floats
const uint VP_TV = 3u;        // dL/dTv, 3 floats
const uint VP_TW = 6u;        // dL/dTw, 3 floats
const uint VP_CENTRE = 9u;    // dL/d(2D centre), 2 floats (pixels)
const uint VP_OPACITY = 11u;  // dL/dopacity (activated, not the logit)
const uint VP_COLOR = 12u;    // dL/d(RGB), 3 floats
const uint VP_NORMAL = 15u;   // dL/d(view-space normal), 3 floats
const uint V_PROJECTED = 18u; // floats per surfel

// Slots of the raster's `counts` (3 u32, host-zeroed per frame; read back by
// Rasterizer::finish_frame, slot 1 feeds the tile sort's count).
const uint COUNT_PAIRS_WANTED = 0u;   // pairs the frame needs (emit_keys)
const uint COUNT_PAIRS_WRITTEN = 1u;  // pairs emitted, at most the capacity (emit_keys)
const uint COUNT_LONGEST_TILE = 2u;   // longest tile list (forward, atomicMax)

// Columns: tangent u, tangent v, normal; q = (w, x, y, z), unit.
mat3 quat_to_rotation(vec4 q) {
    float r = q.x, x = q.y, y = q.z, z = q.w;
    return mat3(
        vec3(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + r * z), 2.0 * (x * z - r * y)),
        vec3(2.0 * (x * y - r * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + r * x)),
        vec3(2.0 * (x * z + r * y), 2.0 * (y * z - r * x), 1.0 - 2.0 * (x * x + y * y)));
}

// dL/dq of a unit quaternion from dL/dR (g[j][i] = dL/dR_ij).
vec4 quat_to_rotation_backward(vec4 q, mat3 g) {
    float r = q.x, x = q.y, y = q.z, z = q.w;
    // Each term: sum_ij dR_ij/dq_k g_ij, rows of dR/dq_k written out.
    float dr = -z * g[1][0] + y * g[2][0] + z * g[0][1] - x * g[2][1] - y * g[0][2] + x * g[1][2];
    float dx = y * g[1][0] + z * g[2][0] + y * g[0][1] - 2.0 * x * g[1][1] - r * g[2][1]
             + z * g[0][2] + r * g[1][2] - 2.0 * x * g[2][2];
    float dy = -2.0 * y * g[0][0] + x * g[1][0] + r * g[2][0] + x * g[0][1] + z * g[2][1]
             - r * g[0][2] + z * g[1][2] - 2.0 * y * g[2][2];
    float dz = -2.0 * z * g[0][0] - r * g[1][0] + x * g[2][0] + r * g[0][1] - 2.0 * z * g[1][1]
             + y * g[2][1] + x * g[0][2] + y * g[1][2];
    return 2.0 * vec4(dr, dx, dy, dz);
}

const float SH_C0 = 0.28209479177387814;
const float SH_C1 = 0.4886025119029199;
const float SH_C2[5] = float[5](1.0925484305920792, -1.0925484305920792, 0.31539156525252005,
                                -1.0925484305920792, 0.5462742152960396);
const float SH_C3[7] = float[7](-0.5900435899266435, 2.890611442640554, -0.4570457994644658,
                                0.3731763325901154, -0.4570457994644658, 1.445305721320277,
                                -0.5900435899266435);

// Real SH basis (3DGS order and signs) for a unit direction; zero past `degree`.
void sh_basis(uint degree, vec3 d, out float b[16]) {
    float x = d.x, y = d.y, z = d.z, xx = x * x, yy = y * y, zz = z * z;
    for (int k = 0; k < 16; ++k) b[k] = 0.0;
    b[0] = SH_C0;
    if (degree >= 1u) {
        b[1] = -SH_C1 * y;
        b[2] = SH_C1 * z;
        b[3] = -SH_C1 * x;
    }
    if (degree >= 2u) {
        b[4] = SH_C2[0] * x * y;
        b[5] = SH_C2[1] * y * z;
        b[6] = SH_C2[2] * (2.0 * zz - xx - yy);
        b[7] = SH_C2[3] * x * z;
        b[8] = SH_C2[4] * (xx - yy);
    }
    if (degree >= 3u) {
        b[9] = SH_C3[0] * y * (3.0 * xx - yy);
        b[10] = SH_C3[1] * x * y * z;
        b[11] = SH_C3[2] * y * (4.0 * zz - xx - yy);
        b[12] = SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
        b[13] = SH_C3[4] * x * (4.0 * zz - xx - yy);
        b[14] = SH_C3[5] * z * (xx - yy);
        b[15] = SH_C3[6] * x * (xx - 3.0 * yy);
    }
}

// Gradients of the basis with respect to the direction's components.
void sh_basis_grad(uint degree, vec3 d, out vec3 g[16]) {
    float x = d.x, y = d.y, z = d.z, xx = x * x, yy = y * y, zz = z * z;
    for (int k = 0; k < 16; ++k) g[k] = vec3(0.0);
    if (degree >= 1u) {
        g[1] = vec3(0.0, -SH_C1, 0.0);
        g[2] = vec3(0.0, 0.0, SH_C1);
        g[3] = vec3(-SH_C1, 0.0, 0.0);
    }
    if (degree >= 2u) {
        g[4] = SH_C2[0] * vec3(y, x, 0.0);
        g[5] = SH_C2[1] * vec3(0.0, z, y);
        g[6] = SH_C2[2] * vec3(-2.0 * x, -2.0 * y, 4.0 * z);
        g[7] = SH_C2[3] * vec3(z, 0.0, x);
        g[8] = SH_C2[4] * vec3(2.0 * x, -2.0 * y, 0.0);
    }
    if (degree >= 3u) {
        g[9] = SH_C3[0] * vec3(6.0 * x * y, 3.0 * xx - 3.0 * yy, 0.0);
        g[10] = SH_C3[1] * vec3(y * z, x * z, x * y);
        g[11] = SH_C3[2] * vec3(-2.0 * x * y, 4.0 * zz - xx - 3.0 * yy, 8.0 * y * z);
        g[12] = SH_C3[3] * vec3(-6.0 * x * z, -6.0 * y * z, 6.0 * zz - 3.0 * xx - 3.0 * yy);
        g[13] = SH_C3[4] * vec3(4.0 * zz - 3.0 * xx - yy, -2.0 * x * y, 8.0 * x * z);
        g[14] = SH_C3[5] * vec3(2.0 * x * z, -2.0 * y * z, xx - yy);
        g[15] = SH_C3[6] * vec3(3.0 * xx - 3.0 * yy, -6.0 * x * y, 0.0);
    }
}

// Tiles [x0, y0, x1, y1) touched by the screen box [lo, hi] (2DGS getRect
// per axis, C truncation: the tiles up to pixel hi - 1; the box's last
// pixel, where the Gaussian is at the cutoff, may fall outside, which saves
// ~8% of the pairs).
uvec4 tile_box(vec2 lo, vec2 hi, uvec2 tiles) {
    float t = float(TILE);
    vec2 n = vec2(tiles);
    return uvec4(clamp(trunc(lo / t), vec2(0.0), n), clamp(trunc((hi + t - 1.0) / t), vec2(0.0), n));
}

// Which tiles a surfel is listed in (preprocess -> emit_keys): the tiles of
// its box and, per tile row, those its footprint reaches. The footprint is
// where min(|uv|^2, 2 |p - centre|^2) <= r2 (the raster's rho): the screen
// ellipse of |uv|^2 <= r2 (a conic: m = x (Tv x Tw) + y (Tw x Tu) + Tu x Tv
// is the raster's k x l) and the low-pass disk, over the pixel centres of
// the row. Like 2DGS's rounding of the box, f32 may move a tile at the
// edge, where alpha is at its cutoff; both passes evaluate rows with
// `precise`, so they agree on every tile.
// 64 bytes = 16 u32 per surfel (src/splat/raster.rs allocates capacity * 16).
struct TileCover {
    uvec4 rect;    // tiles [x0, y0, x1, y1)
    vec4 ellipse;  // centre, half-height (< 0: no ellipse, whole rows), alpha
    vec4 shape;    // beta, gamma, y of its rightmost and leftmost points (relative)
    vec4 disk;     // centre, radius^2
};
// x(y) on the ellipse = centre.x - alpha y +- sqrt(beta - gamma y^2) (y
// relative to its centre).

TileCover tile_cover(vec3 tu, vec3 tv, vec3 tw, vec2 centre, float r2, uvec4 rect) {
    TileCover c;
    c.rect = rect;
    c.ellipse = vec4(0.0, 0.0, -1.0, 0.0);
    c.shape = vec4(0.0);
    c.disk = vec4(centre, 0.5 * r2, 0.0);
    // Relative to the projected surfel centre p0 (uv = 0), where the
    // conic's coefficients are well-conditioned.
    precise vec2 p0 = vec2(tu.z, tv.z) / tw.z;
    precise vec3 u = tu - p0.x * tw;
    precise vec3 v = tv - p0.y * tw;
    precise vec3 a = cross(v, tw);
    precise vec3 b = cross(tw, u);
    precise vec3 m = cross(u, v);
    vec3 w = vec3(1.0, 1.0, -r2);
    precise float q11 = dot(a * a, w);
    precise float q12 = dot(a * b, w);
    precise float q22 = dot(b * b, w);
    precise float q13 = dot(a * m, w);
    precise float q23 = dot(b * m, w);
    precise float q33 = dot(m * m, w);
    precise float det = q11 * q22 - q12 * q12;
    // Not an ellipse (the circle reaches behind the camera), or nearly a
    // segment: list whole rows.
    if (!(q11 > 0.0 && q22 > 0.0 && det > 1e-4 * q11 * q22)) return c;
    precise vec2 e0 = vec2(q12 * q23 - q22 * q13, q12 * q13 - q11 * q23) / det;
    precise float k = -(q33 + q13 * e0.x + q23 * e0.y);
    precise float ex = sqrt(k / det * q22);
    precise float ey = sqrt(k / det * q11);
    precise vec4 ellipse = vec4(p0 + e0, ey, q12 / q11);
    precise vec4 shape = vec4(k / q11, det / q11 / q11, -q12 / q22 * ex, q12 / q22 * ex);
    if (!(k > 0.0) || any(isnan(ellipse)) || any(isinf(ellipse)) || any(isnan(shape)) || any(isinf(shape))) return c;
    c.ellipse = ellipse;
    c.shape = shape;
    return c;
}

// Tiles [x0, x1) of row ty that the footprint reaches, within the rectangle.
uvec2 cover_row(TileCover c, uint ty) {
    float ya = float(ty * TILE), yb = float(ty * TILE + TILE - 1u);
    precise float lo = 1e30;
    precise float hi = -1e30;
    if (c.ellipse.z < 0.0) {
        lo = -1e30;
        hi = 1e30;
    } else {
        // The right edge x(y) is concave with its maximum at the rightmost
        // point: over the band it peaks at that y clamped into the band.
        precise float y0 = max(ya - c.ellipse.y, -c.ellipse.z);
        precise float y1 = min(yb - c.ellipse.y, c.ellipse.z);
        if (y0 <= y1) {
            precise float yr = clamp(c.shape.z, y0, y1);
            precise float yl = clamp(c.shape.w, y0, y1);
            precise float right = -c.ellipse.w * yr + sqrt(max(0.0, c.shape.x - c.shape.y * yr * yr));
            precise float left = -c.ellipse.w * yl - sqrt(max(0.0, c.shape.x - c.shape.y * yl * yl));
            lo = c.ellipse.x + left;
            hi = c.ellipse.x + right;
        }
    }
    precise float dy = clamp(c.disk.y, ya, yb) - c.disk.y;
    precise float h2 = c.disk.z - dy * dy;
    if (h2 >= 0.0) {
        precise float h = sqrt(h2);
        lo = min(lo, c.disk.x - h);
        hi = max(hi, c.disk.x + h);
    }
    if (!(lo <= hi)) return uvec2(c.rect.x);
    float t = float(TILE);
    precise float x0 = ceil((lo - (t - 1.0)) / t);
    precise float x1 = floor(hi / t) + 1.0;
    uint from = uint(clamp(x0, float(c.rect.x), float(c.rect.z)));
    uint to = uint(clamp(x1, float(c.rect.x), float(c.rect.z)));
    return uvec2(from, max(from, to));
}

#endif
