#version 450
// One invocation per surfel. Reads its parameters; writes its Projected
// record (transform rows, 2D centre, opacity, colour, radius, view normal),
// its tile cover and the number of tiles it covers (0 = culled), its depth
// sort key and its id (the identity order the depth sort permutes). Culled:
// behind the near plane, edge-on to the camera, degenerate transform,
// off-screen, or too faint to reach ALPHA_MIN anywhere. The cover's
// rectangle bounds the 3-sigma box per axis (2DGS lists a surfel in the
// square of the box's larger side), shrunk for faint surfels to where alpha
// can reach ALPHA_MIN; within it, each row lists the tiles the footprint
// reaches (surfel.glsl). The radius (the 3-sigma box's larger side) is what
// densification's screen-size rule reads.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "surfel.glsl"
#include "surfel_buffers.glsl"
layout(local_size_x_id = 0) in;

// N = surfels. Bindings 0..3: the set's geometry, world space (shapes in surfel_buffers.glsl).
SURFEL_GEOMETRY(0, readonly)
// [N, color_stride]: 48 = SH coefficient k, channel c at 48 n + 3 k + c (coefficient-major); 3 = RGB
layout(set = 0, binding = 4) readonly buffer Colors { float colors[]; };
layout(set = 0, binding = 5) writeonly buffer Out { Projected projected[]; };  // [N], visible surfels only
layout(set = 0, binding = 6) writeonly buffer TilesTouched { uint tiles_touched[]; };  // [N] 0: culled
// [N] camera z as float bits (0xffffffff: culled), the depth sort's keys
layout(set = 0, binding = 7) writeonly buffer DepthKeys { uint depth_keys[]; };
// [N] n, the depth sort's values (sorted in place into depth order)
layout(set = 0, binding = 8) writeonly buffer SurfelIds { uint surfel_ids[]; };
layout(set = 0, binding = 9) writeonly buffer Covers { TileCover covers[]; };  // [N], visible surfels only
WORK_COUNTERS(10)
#include "camera_push.glsl"

vec3 surfel_color(uint n, vec3 mean) {
    uint base = n * pc.color_stride;
    if (pc.color_stride == 3u) return vec3(colors[base], colors[base + 1u], colors[base + 2u]);
    float b[16];
    sh_basis(pc.sh_degree, normalize(mean - camera_position()), b);
    vec3 c = vec3(0.5);
    for (uint k = 0u; k <= 15u; ++k) {
        if (k >= (pc.sh_degree + 1u) * (pc.sh_degree + 1u)) break;
        c += b[k] * vec3(colors[base + 3u * k], colors[base + 3u * k + 1u], colors[base + 3u * k + 2u]);
    }
    return max(c, vec3(0.0));
}

// The screen box (docs/method.md §1: from T alone) of the surfel's ellipse |uv|^2 <=
// r2: its centre and half-sides; false when degenerate.
bool screen_box(vec3 tu, vec3 tv, vec3 tw, float r2, out vec2 centre, out vec2 extent) {
    vec3 tvec = vec3(r2, r2, -1.0);
    float d = dot(tvec, tw * tw);
    centre = vec2(0.0);
    extent = vec2(0.0);
    if (d == 0.0) return false;
    vec3 f = tvec / d;
    centre = vec2(dot(f, tu * tw), dot(f, tv * tw));
    vec2 sq = vec2(dot(f, tu * tu), dot(f, tv * tv));
    extent = sqrt(max(vec2(1e-4), centre * centre - sq));
    return true;
}

bool project(uint n, out Projected s, out TileCover cover, out uint touched) {
    touched = 0u;
    uvec4 rect;
    vec3 mean = vec3(means[3u * n], means[3u * n + 1u], means[3u * n + 2u]);
    mat3 w2c = mat3(pc.world_to_camera);
    vec3 c = w2c * mean + pc.world_to_camera[3].xyz;
    if (!(c.z > NEAR_PLANE)) return false;
    mat3 r = quat_to_rotation(normalize(quats[n]));
    vec2 scale = exp(log_scales[n]);
    vec3 a = w2c * (r[0] * scale.x);
    vec3 b = w2c * (r[1] * scale.y);
    vec3 tw = vec3(a.z, b.z, c.z);
    vec3 tu = pc.intrinsics.x * vec3(a.x, b.x, c.x) + pc.intrinsics.z * tw;
    vec3 tv = pc.intrinsics.y * vec3(a.y, b.y, c.y) + pc.intrinsics.w * tw;
    vec3 normal = w2c * r[2];
    float cos_view = -dot(c, normal);
    if (cos_view == 0.0) return false;
    if (cos_view < 0.0) normal = -normal;
    vec2 centre, extent;
    if (!screen_box(tu, tv, tw, CUTOFF * CUTOFF, centre, extent)) return false;
    vec2 reach = max(extent, vec2(CUTOFF * FILTER_SIZE));
    float radius = ceil(max(reach.x, reach.y));
    if (any(isnan(centre)) || any(isinf(centre)) || isinf(radius) || isnan(radius)) return false;
    // Past rho = 2 ln(opacity / ALPHA_MIN) alpha < ALPHA_MIN: a faint surfel
    // reaches no pixel beyond that ellipse (and the low-pass disk of it).
    float opacity = 1.0 / (1.0 + exp(-opacity_logits[n]));
    float faint = 2.0 * log(opacity / ALPHA_MIN);
    if (!(faint > 0.0)) return false;
    if (faint >= CUTOFF * CUTOFF) {
        rect = tile_box(centre - ceil(reach), centre + ceil(reach), uvec2(pc.tiles_x, pc.tiles_y));
    } else {
        vec2 faint_centre, faint_extent;
        if (!screen_box(tu, tv, tw, faint, faint_centre, faint_extent)) return false;
        float disk = ceil(sqrt(faint) * FILTER_SIZE);
        vec2 lo = min(faint_centre - ceil(faint_extent), centre - disk);
        vec2 hi = max(faint_centre + ceil(faint_extent), centre + disk);
        if (any(isnan(lo)) || any(isnan(hi))) return false;
        rect = tile_box(lo, hi, uvec2(pc.tiles_x, pc.tiles_y));
    }
    if (rect.z <= rect.x || rect.w <= rect.y) return false;
    cover = tile_cover(tu, tv, tw, centre, min(faint, CUTOFF * CUTOFF), rect);
    for (uint ty = rect.y; ty < rect.w; ++ty) {
        uvec2 row = cover_row(cover, ty);
        touched += row.y - row.x;
    }
    if (touched == 0u) return false;
    s.tu_cx = vec4(tu, centre.x);
    s.tv_cy = vec4(tv, centre.y);
    s.tw_opacity = vec4(tw, opacity);
    s.color_radius = vec4(surfel_color(n, mean), radius);
    s.normal_depth = vec4(normal, c.z);
    return true;
}

void main() {
    uint n = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (n >= pc.count) return;
    Projected s;
    TileCover cover;
    uint touched;
    bool visible = project(n, s, cover, touched);
    if (visible) {
        projected[n] = s;
        covers[n] = cover;
    }
    tiles_touched[n] = visible ? touched : 0u;
    // Positive floats order as their bits; culled surfels sort last.
    depth_keys[n] = visible ? floatBitsToUint(s.normal_depth.w) : 0xffffffffu;
    surfel_ids[n] = n;
    // Work (work.glsl): the rotation, the ray-splat transform, the screen
    // box, the footprint's conic and the SH colour (~400 at degree 3); the
    // geometry and SH (40 + 192 bytes) read, the record, cover, count, key
    // and id (80 + 64 + 12 bytes) written by a visible surfel.
    count_work(visible ? 400u : 60u, 232u + (visible ? 156u : 12u));
}
