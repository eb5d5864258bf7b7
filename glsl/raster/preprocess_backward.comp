#version 450
// One invocation per surfel (culled ones, tiles_touched == 0, are skipped):
// turns the raster backward's per-surfel gradients (transform rows, 2D centre,
// opacity, colour, normal) into gradients of the parameters and ADDS them to
// v_means.. v_colors (several views can accumulate before the optimiser
// consumes them). Also accumulates densification statistics: |dL/dcentre| in
// NDC units (2DGS's signal), a visibility count and the max screen radius.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "surfel.glsl"
#include "surfel_buffers.glsl"
#include "densify.glsl"
layout(local_size_x_id = 0) in;

// N = surfels; the forward's surfel set and outputs (shapes as in preprocess.comp).
layout(set = 0, binding = 0) readonly buffer Means { float means[]; };         // [N, 3] world space
layout(set = 0, binding = 1) readonly buffer Quats { vec4 quats[]; };          // [N] (w, x, y, z)
layout(set = 0, binding = 2) readonly buffer LogScales { vec2 log_scales[]; }; // [N]
layout(set = 0, binding = 3) readonly buffer Colors { float colors[]; };       // [N, color_stride]
layout(set = 0, binding = 4) readonly buffer In { Projected projected[]; };    // [N]
layout(set = 0, binding = 5) readonly buffer TilesTouched { uint tiles_touched[]; };  // [N] 0: culled
// [N, V_PROJECTED] the raster backward's gradient records (VP_*, surfel.glsl)
layout(set = 0, binding = 6) readonly buffer VProjected { float v_projected[]; };
// Bindings 7..10: dL/d geometry, [N] each as in surfel_buffers.glsl, += (views accumulate).
SURFEL_GEOMETRY_OF(7, , V, v_)
layout(set = 0, binding = 11) buffer VColors { float v_colors[]; };  // [N, color_stride] dL/dcolors, +=
// [N, STATS_FLOATS] densification statistics (STATS_*, densify.glsl): += gradient norm and view
// count, max= screen radius
layout(set = 0, binding = 12) buffer Stats { float densify_stats[]; };
WORK_COUNTERS(13)
#include "camera_push.glsl"

vec3 vp3(uint base, uint at) {
    return vec3(v_projected[base + at], v_projected[base + at + 1u], v_projected[base + at + 2u]);
}

// Adds the colour gradient to the SH coefficients (or RGB) and returns dL/dmean
// through the view direction.
vec3 color_backward(uint n, vec3 mean, vec3 v_color) {
    uint base = n * pc.color_stride;
    if (pc.color_stride == 3u) {
        for (uint c = 0u; c < 3u; ++c) v_colors[base + c] += v_color[c];
        return vec3(0.0);
    }
    vec3 offset = mean - camera_position();
    vec3 dir = normalize(offset);
    float b[16];
    vec3 g[16];
    sh_basis(pc.sh_degree, dir, b);
    sh_basis_grad(pc.sh_degree, dir, g);
    uint coeffs = (pc.sh_degree + 1u) * (pc.sh_degree + 1u);
    vec3 raw = vec3(0.5);
    for (uint k = 0u; k < coeffs; ++k)
        raw += b[k] * vec3(colors[base + 3u * k], colors[base + 3u * k + 1u], colors[base + 3u * k + 2u]);
    v_color = mix(v_color, vec3(0.0), lessThan(raw, vec3(0.0)));  // clamped at 0
    vec3 v_dir = vec3(0.0);
    for (uint k = 0u; k < coeffs; ++k) {
        vec3 coef = vec3(colors[base + 3u * k], colors[base + 3u * k + 1u], colors[base + 3u * k + 2u]);
        for (uint c = 0u; c < 3u; ++c) v_colors[base + 3u * k + c] += b[k] * v_color[c];
        v_dir += dot(coef, v_color) * g[k];
    }
    return (v_dir - dir * dot(dir, v_dir)) / length(offset);
}

void main() {
    uint n = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (n >= pc.count || tiles_touched[n] == 0u) return;
    Projected s = projected[n];
    uint base = n * V_PROJECTED;
    vec3 tu = s.tu_cx.xyz, tv = s.tv_cy.xyz, tw = s.tw_opacity.xyz;
    vec2 centre = vec2(s.tu_cx.w, s.tv_cy.w);
    vec3 v_tu = vp3(base, VP_TU), v_tv = vp3(base, VP_TV), v_tw = vp3(base, VP_TW);
    vec2 v_centre = vec2(v_projected[base + VP_CENTRE], v_projected[base + (VP_CENTRE + 1u)]);
    float v_opacity = v_projected[base + VP_OPACITY];
    vec3 v_color = vp3(base, VP_COLOR), v_normal = vp3(base, VP_NORMAL);

    // centre = (f·(Tu∘Tw), f·(Tv∘Tw)), f = tvec / (tvec·(Tw∘Tw))
    vec3 tvec = vec3(CUTOFF * CUTOFF, CUTOFF * CUTOFF, -1.0);
    float d = dot(tvec, tw * tw);
    vec3 f = tvec / d;
    v_tu += v_centre.x * f * tw;
    v_tv += v_centre.y * f * tw;
    float v_d = -dot(v_centre, centre) / d;
    v_tw += v_centre.x * f * tu + v_centre.y * f * tv + v_d * 2.0 * tvec * tw;

    vec2 v_ndc = vec2(v_tu.z * float(pc.width), v_tv.z * float(pc.height)) * (0.5 * tw.z);
    densify_stats[STATS_FLOATS * n] += length(v_ndc);  // STATS_GRAD (offset 0)
    densify_stats[STATS_FLOATS * n + STATS_SEEN] += 1.0;
    densify_stats[STATS_FLOATS * n + STATS_MAX_RADIUS] =
        max(densify_stats[STATS_FLOATS * n + STATS_MAX_RADIUS], s.color_radius.w);

    // Tu = fx (a.x, b.x, c.x) + cx Tw, Tv = fy (a.y, b.y, c.y) + cy Tw, Tw = (a.z, b.z, c.z)
    vec4 k = pc.intrinsics;
    vec3 v_a = vec3(k.x * v_tu.x, k.y * v_tv.x, k.z * v_tu.x + k.w * v_tv.x + v_tw.x);
    vec3 v_b = vec3(k.x * v_tu.y, k.y * v_tv.y, k.z * v_tu.y + k.w * v_tv.y + v_tw.y);
    vec3 v_c = vec3(k.x * v_tu.z, k.y * v_tv.z, k.z * v_tu.z + k.w * v_tv.z + v_tw.z);
    mat3 rt = transpose(mat3(pc.world_to_camera));
    vec4 q = quats[n];
    float qnorm = length(q);
    vec4 qn = q / qnorm;
    mat3 r = quat_to_rotation(qn);
    vec2 scale = exp(log_scales[n]);
    vec3 wa = rt * v_a, wb = rt * v_b;
    v_log_scales[n] += vec2(dot(wa, r[0]) * scale.x, dot(wb, r[1]) * scale.y);
    float sign_n = dot(s.normal_depth.xyz, mat3(pc.world_to_camera) * r[2]) > 0.0 ? 1.0 : -1.0;
    mat3 v_r = mat3(scale.x * wa, scale.y * wb, sign_n * (rt * v_normal));
    vec4 v_qn = quat_to_rotation_backward(qn, v_r);
    v_quats[n] += (v_qn - qn * dot(v_qn, qn)) / qnorm;

    float opacity = s.tw_opacity.w;
    v_opacity_logits[n] += v_opacity * opacity * (1.0 - opacity);
    vec3 mean = vec3(means[3u * n], means[3u * n + 1u], means[3u * n + 2u]);
    vec3 v_mean = rt * v_c + color_backward(n, mean, v_color);
    for (uint c = 0u; c < 3u; ++c) v_means[3u * n + c] += v_mean[c];
    // Work (work.glsl): the transform's and rotation's chain rules and the
    // SH colour's backward (~450 at degree 3); the record, gradient record,
    // geometry and SH read (80 + 72 + 40 + 192 bytes), the geometry's and
    // SH's gradients and the densify statistics updated (2 x (40 + 192 + 12)).
    count_work(450u, 384u + 488u);
}
