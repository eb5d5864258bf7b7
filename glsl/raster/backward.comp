#version 450
// One workgroup per 16x16 tile, one invocation per PIXELS pixels of a tile
// column, (x, y + q TILE / PIXELS) for q < PIXELS: each staged record, subgroup
// sum and atomic serves all of them, so more pixels per invocation mean fewer
// memory instructions per pixel (lavapipe runs those one lane at a time).
// Replays the tile's list back to front from each pixel's last contributor,
// recovering T by division by (1 - alpha), and differentiates every output
// plane with respect to each surfel's transform rows, 2D centre, opacity,
// colour and normal. Per surfel, the subgroup sums its lanes'
// gradients and lanes 0..3 add them to v_projected with float atomics
// (V_PROJECTED floats per surfel, zeroed by the host). Batches are staged in
// shared memory as in the forward; batches past the tile's largest last
// contributor are skipped.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_EXT_shader_atomic_float : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "surfel.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;  // TILE * TILE / PIXELS

// The forward's inputs and outputs (forward.comp has their shapes), the
// cotangents, and the accumulators. N = surfels, H x W pixels.
layout(set = 0, binding = 0) readonly buffer In { Projected projected[]; };               // [N]
layout(set = 0, binding = 1) readonly buffer EntrySurfels { uint surfel_from_entry[]; };  // [pairs]
layout(set = 0, binding = 2) readonly buffer Ranges { uvec2 ranges[]; };                  // [tiles + 1]
layout(set = 0, binding = 3) readonly buffer Maps { float maps[]; };                      // [14, H, W]
layout(set = 0, binding = 4) readonly buffer Contributors { uint contributors[]; };       // [2, H, W]
// [10, H, W] planar dL/d(output plane), planes CH_RED .. CH_DISTORTION (channel::OUTPUTS)
layout(set = 0, binding = 5) readonly buffer Cotangents { float v_maps[]; };
// [N, V_PROJECTED] per-surfel gradient records (VP_*, surfel.glsl), += by float atomics; host-zeroed
layout(set = 0, binding = 6) buffer VProjected { float v_projected[]; };
WORK_COUNTERS(7)
#include "raster_push.glsl"

// Work (work.glsl): per (pixel, record) the intersection, as the forward's
// evaluation; per hit the replay step and every gradient. Per loaded record
// its id and Projected; per pixel the forward's planes and contributors
// and the cotangents; per atomic add, a float read and written.
const uint FLOPS_INTERSECT = 41u;
const uint FLOPS_BACKPROP = 125u;
const uint BYTES_LOAD = 84u;
const uint BYTES_PIXEL = 4u * (14u + 2u + 10u);
uint atomic_bytes = 0u;

// PIXELS, BATCH and FOR_PIXEL: raster_push.glsl.
shared Projected batch[BATCH];
shared uint batch_ids[BATCH];
shared uint max_last;

// Sums a vec4 of gradients over the subgroup; lanes 0..n-1 add one
// component each to v_projected[base + at ..] (one atomic instruction, not n).
// main() writes the record's fields (VP_*) in order as vec4 chunks at 0, 4,
// 8, 12 and 16, which straddle the fields.
void add4(uint base, uint at, vec4 v, uint n) {
    vec4 sum = subgroupAdd(v);
    uint lane = gl_SubgroupInvocationID;
    if (lane < n) {
        atomicAdd(v_projected[base + at + lane], sum[lane]);
        atomic_bytes += 8u;
    }
}

// One pixel's forward results, cotangents and replay state.
struct Pixel {
    vec2 at;
    bool inside;
    float t, final_t, m1, m2, shift, a_total, v_background;
    uint last, median;
    vec3 v_color, v_normal;
    float v_alpha_map, v_depth, v_median, v_distortion;
    // dL/dw of the later entries, accumulated as sum_{i>k} u_i α_i prod_{k<j<i}(1-α_j).
    float acc_u, later_alpha, later_u;
};

Pixel load_pixel(uvec2 pix) {
    Pixel px;
    px.at = vec2(pix);
    px.inside = pix.x < pc.width && pix.y < pc.height;
    px.final_t = 1.0;
    px.m1 = 0.0;
    px.m2 = 0.0;
    px.shift = 0.0;
    px.last = 0u;
    px.median = 0u;
    px.v_color = vec3(0.0);
    px.v_normal = vec3(0.0);
    px.v_alpha_map = 0.0;
    px.v_depth = 0.0;
    px.v_median = 0.0;
    px.v_distortion = 0.0;
    if (px.inside) {
        uint plane = pc.width * pc.height, at = pix.y * pc.width + pix.x;
        px.final_t = maps[CH_FINAL_T * plane + at];
        px.m1 = maps[CH_M1 * plane + at];
        px.m2 = maps[CH_M2 * plane + at];
        px.shift = maps[CH_M_SHIFT * plane + at];
        px.last = contributors[at];
        px.median = contributors[plane + at];
        for (uint c = 0u; c < 3u; ++c) {
            px.v_color[c] = v_maps[(CH_RED + c) * plane + at];
            px.v_normal[c] = v_maps[(CH_NORMAL + c) * plane + at];
        }
        px.v_alpha_map = v_maps[CH_ALPHA * plane + at];
        px.v_depth = v_maps[CH_DEPTH * plane + at];
        px.v_median = v_maps[CH_MEDIAN_DEPTH * plane + at];
        px.v_distortion = v_maps[CH_DISTORTION * plane + at];
    }
    px.t = px.final_t;
    px.a_total = 1.0 - px.final_t;
    px.v_background = dot(pc.background.rgb, px.v_color);
    px.acc_u = 0.0;
    px.later_alpha = 0.0;
    px.later_u = 0.0;
    return px;
}

// Where a surfel meets a pixel's ray.
struct Hit {
    vec3 k, l, p;
    vec2 uv, d;
    float rho3d, rho2d, z, gauss, raw, alpha;
    bool hit;
};

Hit intersect(Projected s, uint entry, Pixel px) {
    Hit h;
    vec3 tw = s.tw_opacity.xyz;
    h.k = px.at.x * tw - s.tu_cx.xyz;
    h.l = px.at.y * tw - s.tv_cy.xyz;
    h.p = cross(h.k, h.l);
    h.hit = px.inside && entry <= px.last && h.p.z != 0.0;
    h.uv = h.hit ? h.p.xy / h.p.z : vec2(0.0);
    h.rho3d = dot(h.uv, h.uv);
    h.d = vec2(s.tu_cx.w, s.tv_cy.w) - px.at;
    h.rho2d = LOWPASS * dot(h.d, h.d);
    h.z = hit_depth(h.uv, tw, h.rho3d <= h.rho2d);
    h.gauss = exp(-0.5 * min(h.rho3d, h.rho2d));
    h.raw = s.tw_opacity.w * h.gauss;
    h.alpha = min(ALPHA_MAX, h.raw);
    h.hit = h.hit && h.z >= NEAR_PLANE && h.alpha >= ALPHA_MIN;
    return h;
}

// Gradients of one surfel, summed over this invocation's pixels.
struct Grad {
    vec3 tu, tv, tw, color, normal;
    vec2 centre;
    float opacity;
};

// Steps a pixel's replay back over a surfel it hit and adds the surfel's gradients.
void backprop(Projected s, uint entry, Hit h, inout Pixel px, inout Grad g) {
    if (!h.hit) return;
    vec3 tw = s.tw_opacity.xyz;
    float alpha = h.alpha, z = h.z;
    px.t /= 1.0 - alpha;
    float w = alpha * px.t;
    float m = FAR_PLANE / (FAR_PLANE - NEAR_PLANE) * (1.0 - NEAR_PLANE / z) - px.shift;
    float u = dot(px.v_color, s.color_radius.rgb) + px.v_depth * z + px.v_alpha_map
            + dot(px.v_normal, s.normal_depth.xyz)
            + px.v_distortion * (m * m * px.a_total + px.m2 - 2.0 * m * px.m1);
    px.acc_u = px.later_alpha * px.later_u + (1.0 - px.later_alpha) * px.acc_u;
    float v_alpha = px.t * (u - px.acc_u) - px.final_t * px.v_background / (1.0 - alpha);
    px.later_alpha = alpha;
    px.later_u = u;
    float dm_dz = FAR_PLANE * NEAR_PLANE / ((FAR_PLANE - NEAR_PLANE) * z * z);
    float v_z = px.v_depth * w + px.v_distortion * 2.0 * w * (m * px.a_total - px.m1) * dm_dz;
    if (entry == px.median) v_z += px.v_median;
    bool clamped = h.raw > ALPHA_MAX;
    g.opacity += clamped ? 0.0 : v_alpha * h.gauss;
    float v_rho = clamped ? 0.0 : -0.5 * h.gauss * v_alpha * s.tw_opacity.w;
    vec2 v_uv = vec2(0.0);
    vec3 v_tw = vec3(0.0, 0.0, v_z);
    if (h.rho3d <= h.rho2d) {
        v_uv = v_z * tw.xy + v_rho * 2.0 * h.uv;
        v_tw.xy = v_z * h.uv;
    } else {
        g.centre += v_rho * 2.0 * LOWPASS * h.d;
    }
    vec3 v_p = vec3(v_uv / h.p.z, -dot(v_uv, h.p.xy) / (h.p.z * h.p.z));
    vec3 v_k = cross(h.l, v_p);
    vec3 v_l = cross(v_p, h.k);
    g.tu -= v_k;
    g.tv -= v_l;
    g.tw += v_tw + px.at.x * v_k + px.at.y * v_l;
    g.color += w * px.v_color;
    g.normal += w * px.v_normal;
}

void main() {
    uint tile = linear_workgroup();
    uint lid = gl_LocalInvocationID.x;
    uvec2 first = tile_pixel(tile);  // the tile's top TILE / PIXELS rows
    Pixel px[TILE];
    uint last = 0u;
    FOR_PIXEL(q) {
        px[q] = load_pixel(first + uvec2(0u, q * (TILE / PIXELS)));
        last = max(last, px[q].last);
    }
    uvec2 range = ranges[tile];
    if (lid == 0u) max_last = 0u;
    barrier();
    atomicMax(max_last, last);
    barrier();
    uint entries = min(range.y - range.x, max_last);
    uint evaluated = 0u, hit = 0u, loaded = 0u;

    for (uint batch_end = entries; batch_end > 0u;) {
        uint batch_start = batch_end > BATCH ? batch_end - BATCH : 0u;
        uint load = range.x + batch_start + lid;
        if (batch_start + lid < batch_end) {
            uint id = surfel_from_entry[load];
            batch_ids[lid] = id;
            batch[lid] = projected[id];
            ++loaded;
        }
        barrier();
        for (uint j = batch_end - batch_start; j-- > 0u;) {
            uint entry = batch_start + j + 1u;
            Projected s = batch[j];
            Hit hits[TILE];
            bool any_hit = false;
            FOR_PIXEL(q) {
                hits[q] = intersect(s, entry, px[q]);
                any_hit = any_hit || hits[q].hit;
                hit += hits[q].hit ? 1u : 0u;
            }
            evaluated += PIXELS;
            if (!subgroupAny(any_hit)) continue;
            Grad g = Grad(vec3(0.0), vec3(0.0), vec3(0.0), vec3(0.0), vec3(0.0), vec2(0.0), 0.0);
            FOR_PIXEL(q) backprop(s, entry, hits[q], px[q], g);
            uint base = batch_ids[j] * V_PROJECTED;
            add4(base, VP_TU, vec4(g.tu, g.tv.x), 4u);
            add4(base, VP_TV + 1u, vec4(g.tv.yz, g.tw.xy), 4u);
            add4(base, VP_TW + 2u, vec4(g.tw.z, g.centre, g.opacity), 4u);
            add4(base, VP_COLOR, vec4(g.color, g.normal.x), 4u);
            add4(base, VP_NORMAL + 1u, vec4(g.normal.yz, 0.0, 0.0), 2u);
        }
        barrier();
        batch_end = batch_start;
    }
    count_work(FLOPS_INTERSECT * evaluated + FLOPS_BACKPROP * hit,
               8u + BYTES_PIXEL * PIXELS + BYTES_LOAD * loaded + atomic_bytes);
}
