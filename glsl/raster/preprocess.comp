#version 450
// One invocation per surfel. Reads its parameters; writes its Projected
// record (transform rows, 2D centre, opacity, colour, radius, view normal),
// its tile rectangle and the number of tiles in it (0 = culled), its depth
// sort key and its id (the identity order the depth sort permutes). Culled:
// behind the near plane, edge-on to the camera, degenerate transform, or
// off-screen. The rectangle bounds the 3-sigma box per axis (2DGS lists a
// surfel in the square of the box's larger side: an elongated surfel's
// extra tiles hold no pixel it reaches); the radius (the larger side) is
// what densification's screen-size rule reads.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "surfel.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Means { float means[]; };
layout(set = 0, binding = 1) readonly buffer Quats { vec4 quats[]; };
layout(set = 0, binding = 2) readonly buffer LogScales { vec2 log_scales[]; };
layout(set = 0, binding = 3) readonly buffer OpacityLogits { float opacity_logits[]; };
layout(set = 0, binding = 4) readonly buffer Colors { float colors[]; };
layout(set = 0, binding = 5) writeonly buffer Out { Projected projected[]; };
layout(set = 0, binding = 6) writeonly buffer TilesTouched { uint tiles_touched[]; };
layout(set = 0, binding = 7) writeonly buffer DepthKeys { uint depth_keys[]; };
layout(set = 0, binding = 8) writeonly buffer SurfelIds { uint surfel_ids[]; };
layout(set = 0, binding = 9) writeonly buffer Rects { uvec4 rects[]; };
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

bool project(uint n, out Projected s, out uvec4 rect) {
    rect = uvec4(0u);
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
    // Bounding box from T alone (NOTES §1).
    vec3 tvec = vec3(CUTOFF * CUTOFF, CUTOFF * CUTOFF, -1.0);
    float d = dot(tvec, tw * tw);
    if (d == 0.0) return false;
    vec3 f = tvec / d;
    vec2 centre = vec2(dot(f, tu * tw), dot(f, tv * tw));
    vec2 sq = vec2(dot(f, tu * tu), dot(f, tv * tv));
    vec2 extent = sqrt(max(vec2(1e-4), centre * centre - sq));
    vec2 reach = max(extent, vec2(CUTOFF * FILTER_SIZE));
    float radius = ceil(max(reach.x, reach.y));
    if (any(isnan(centre)) || any(isinf(centre)) || isinf(radius) || isnan(radius)) return false;
    rect = tile_rect(centre, ceil(reach), uvec2(pc.tiles_x, pc.tiles_y));
    if (rect.z <= rect.x || rect.w <= rect.y) return false;
    float opacity = 1.0 / (1.0 + exp(-opacity_logits[n]));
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
    uvec4 rect;
    bool visible = project(n, s, rect);
    if (visible) {
        projected[n] = s;
        rects[n] = rect;
    }
    tiles_touched[n] = visible ? (rect.z - rect.x) * (rect.w - rect.y) : 0u;
    // Positive floats order as their bits; culled surfels sort last.
    depth_keys[n] = visible ? floatBitsToUint(s.normal_depth.w) : 0xffffffffu;
    surfel_ids[n] = n;
}
