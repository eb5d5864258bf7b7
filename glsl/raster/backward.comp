#version 450
// One workgroup per 16x16 tile, one invocation per pixel: replays the tile's
// list back to front from each pixel's last contributor, recovering T by
// division by (1 - alpha), and differentiates every output plane with respect
// to each surfel's transform rows, 2D centre, opacity, colour and normal.
// Per surfel, the subgroup sums its lanes' gradients and one lane adds them to
// v_projected with float atomics (V_PROJECTED floats per surfel, zeroed by the
// host). Batches are staged in shared memory as in the forward; batches past
// the tile's largest last contributor are skipped.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_EXT_shader_atomic_float : require
#include "common.glsl"
#include "surfel.glsl"
layout(local_size_x = 256) in;

layout(set = 0, binding = 0) readonly buffer In { Projected projected[]; };
layout(set = 0, binding = 1) readonly buffer EntrySurfels { uint surfel_from_entry[]; };
layout(set = 0, binding = 2) readonly buffer Ranges { uvec2 ranges[]; };
layout(set = 0, binding = 3) readonly buffer Maps { float maps[]; };
layout(set = 0, binding = 4) readonly buffer Contributors { uint contributors[]; };
layout(set = 0, binding = 5) readonly buffer Cotangents { float v_maps[]; };
layout(set = 0, binding = 6) buffer VProjected { float v_projected[]; };
#include "raster_push.glsl"

const uint BATCH = 256u;
shared Projected batch[BATCH];
shared uint batch_ids[BATCH];
shared uint max_last;

// Sums a vec4 of gradients over the subgroup; lanes 0..n-1 add one
// component each to v_projected[base + at ..] (one atomic instruction, not n:
// lavapipe runs each one lane at a time).
void add4(uint base, uint at, vec4 v, uint n) {
    vec4 sum = subgroupAdd(v);
    uint lane = gl_SubgroupInvocationID;
    if (lane < n) atomicAdd(v_projected[base + at + lane], sum[lane]);
}

void main() {
    uint tile = linear_workgroup();
    uvec2 pix = tile_pixel(tile);
    bool inside = pix.x < pc.width && pix.y < pc.height;
    vec2 pixf = vec2(pix);
    uvec2 range = ranges[tile];
    uint plane = pc.width * pc.height;
    uint at = pix.y * pc.width + pix.x;

    float t = 1.0, final_t = 1.0, m1 = 0.0, m2 = 0.0, shift = 0.0;
    uint last = 0u, median = 0u;
    vec3 v_color = vec3(0.0), v_normal = vec3(0.0);
    float v_alpha_map = 0.0, v_depth = 0.0, v_median = 0.0, v_distortion = 0.0;
    if (inside) {
        final_t = maps[CH_FINAL_T * plane + at];
        t = final_t;
        m1 = maps[CH_M1 * plane + at];
        m2 = maps[CH_M2 * plane + at];
        shift = maps[CH_M_SHIFT * plane + at];
        last = contributors[at];
        median = contributors[plane + at];
        for (uint c = 0u; c < 3u; ++c) {
            v_color[c] = v_maps[(CH_RED + c) * plane + at];
            v_normal[c] = v_maps[(CH_NORMAL + c) * plane + at];
        }
        v_alpha_map = v_maps[CH_ALPHA * plane + at];
        v_depth = v_maps[CH_DEPTH * plane + at];
        v_median = v_maps[CH_MEDIAN_DEPTH * plane + at];
        v_distortion = v_maps[CH_DISTORTION * plane + at];
    }
    float a_total = 1.0 - final_t;
    float v_background = dot(pc.background.rgb, v_color);
    if (gl_LocalInvocationID.x == 0u) max_last = 0u;
    barrier();
    atomicMax(max_last, last);
    barrier();
    uint entries = min(range.y - range.x, max_last);

    // dL/dw of the later entry, accumulated as sum_{i>k} u_i α_i prod_{k<j<i}(1-α_j).
    float acc_u = 0.0, later_alpha = 0.0, later_u = 0.0;
    for (uint batch_end = entries; batch_end > 0u;) {
        uint batch_start = batch_end > BATCH ? batch_end - BATCH : 0u;
        uint load = range.x + batch_start + gl_LocalInvocationID.x;
        if (batch_start + gl_LocalInvocationID.x < batch_end) {
            uint id = surfel_from_entry[load];
            batch_ids[gl_LocalInvocationID.x] = id;
            batch[gl_LocalInvocationID.x] = projected[id];
        }
        barrier();
        for (uint j = batch_end - batch_start; j-- > 0u;) {
            uint entry = batch_start + j + 1u;
            Projected s = batch[j];
            vec3 tw = s.tw_opacity.xyz;
            vec3 k = pixf.x * tw - s.tu_cx.xyz;
            vec3 l = pixf.y * tw - s.tv_cy.xyz;
            vec3 p = cross(k, l);
            bool hit = inside && entry <= last && p.z != 0.0;
            vec2 uv = hit ? p.xy / p.z : vec2(0.0);
            float rho3d = dot(uv, uv);
            vec2 d = vec2(s.tu_cx.w, s.tv_cy.w) - pixf;
            float rho2d = LOWPASS * dot(d, d);
            float z = uv.x * tw.x + uv.y * tw.y + tw.z;
            float opacity = s.tw_opacity.w;
            float gauss = exp(-0.5 * min(rho3d, rho2d));
            float raw = opacity * gauss;
            float alpha = min(ALPHA_MAX, raw);
            hit = hit && z >= NEAR_PLANE && alpha >= ALPHA_MIN;
            if (!subgroupAny(hit)) continue;

            vec3 v_tu = vec3(0.0), v_tv = vec3(0.0), v_tw = vec3(0.0);
            vec2 v_centre = vec2(0.0);
            float v_opacity = 0.0, w = 0.0;
            if (hit) {
                t /= 1.0 - alpha;
                w = alpha * t;
                float m = FAR_PLANE / (FAR_PLANE - NEAR_PLANE) * (1.0 - NEAR_PLANE / z) - shift;
                float u = dot(v_color, s.color_radius.rgb) + v_depth * z + v_alpha_map
                        + dot(v_normal, s.normal_depth.xyz)
                        + v_distortion * (m * m * a_total + m2 - 2.0 * m * m1);
                acc_u = later_alpha * later_u + (1.0 - later_alpha) * acc_u;
                float v_alpha = t * (u - acc_u) - final_t * v_background / (1.0 - alpha);
                later_alpha = alpha;
                later_u = u;
                float dm_dz = FAR_PLANE * NEAR_PLANE / ((FAR_PLANE - NEAR_PLANE) * z * z);
                float v_z = v_depth * w + v_distortion * 2.0 * w * (m * a_total - m1) * dm_dz;
                if (entry == median) v_z += v_median;
                bool clamped = raw > ALPHA_MAX;
                v_opacity = clamped ? 0.0 : v_alpha * gauss;
                float v_rho = clamped ? 0.0 : -0.5 * gauss * v_alpha * opacity;
                vec2 v_uv = v_z * tw.xy;
                v_tw = v_z * vec3(uv, 1.0);
                if (rho3d <= rho2d) v_uv += v_rho * 2.0 * uv;
                else v_centre = v_rho * 2.0 * LOWPASS * d;
                vec3 v_p = vec3(v_uv / p.z, -dot(v_uv, p.xy) / (p.z * p.z));
                vec3 v_k = cross(l, v_p);
                vec3 v_l = cross(v_p, k);
                v_tu = -v_k;
                v_tv = -v_l;
                v_tw += pixf.x * v_k + pixf.y * v_l;
            }
            uint base = batch_ids[j] * V_PROJECTED;
            vec3 v_col = w * v_color, v_nrm = w * v_normal;
            add4(base, 0u, vec4(v_tu, v_tv.x), 4u);
            add4(base, 4u, vec4(v_tv.yz, v_tw.xy), 4u);
            add4(base, 8u, vec4(v_tw.z, v_centre, v_opacity), 4u);
            add4(base, 12u, vec4(v_col, v_nrm.x), 4u);
            add4(base, 16u, vec4(v_nrm.yz, 0.0, 0.0), 2u);
        }
        barrier();
        batch_end = batch_start;
    }
}
