#version 450
// One workgroup per 16x16 tile, one invocation per pixel. The tile's
// depth-ordered surfel list is staged through shared memory in batches of
// 256 (one record loaded per invocation, then a barrier); each pixel blends
// front to back until its transmittance would drop below T_MIN. Writes every
// output plane for in-image pixels plus the last and median contributor.
// The workgroup stops once all its pixels are done (counted in shared memory,
// read only after the batch's closing barrier). Also records the longest
// tile list in counts[2] (the host checks it against loop budgets).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "surfel.glsl"
#include "work.glsl"
layout(local_size_x = 256) in;

// N = surfels, H x W pixels, pairs = sorted (tile, surfel) pairs (at most the pair capacity).
// [N] by surfel id (surfel.glsl); only visible surfels' records are current
layout(set = 0, binding = 0) readonly buffer In { Projected projected[]; };
// [pairs] surfel id of each pair, sorted by tile, then front to back
layout(set = 0, binding = 1) readonly buffer EntrySurfels { uint surfel_from_entry[]; };
// [tiles + 1] (start, end) of each tile's pairs (tile_ranges.comp; + 1: the sentinel tile)
layout(set = 0, binding = 2) readonly buffer Ranges { uvec2 ranges[]; };
// [14, H, W] planar output planes CH_* (surfel.glsl), overwritten for in-image pixels
layout(set = 0, binding = 3) writeonly buffer Maps { float maps[]; };
// [2, H, W]: last, then median-depth contributor, as 1-based positions in the tile's list (0: none)
layout(set = 0, binding = 4) writeonly buffer Contributors { uint contributors[]; };
layout(set = 0, binding = 5) buffer Counts { uint counts[]; };  // [3] COUNT_* (surfel.glsl); max into [2]
WORK_COUNTERS(6)
#include "raster_push.glsl"

// Work (work.glsl): per record a pixel evaluates (its rows, the cross
// product, uv, both rho, the hit depth, alpha) and per record it blends
// (transmittance, distortion moments, colour, normal, depth).
const uint FLOPS_EVALUATE = 41u;
const uint FLOPS_BLEND = 33u;
// Per loaded record: its id and its Projected (80 bytes); per pixel written:
// 14 planes and 2 contributors; per invocation: the tile's range.
const uint BYTES_LOAD = 84u;
const uint BYTES_PIXEL = 64u;

const uint BATCH = 256u;
shared Projected batch[BATCH];
shared uint pixels_done;

void main() {
    uint tile = linear_workgroup();
    uvec2 pix = tile_pixel(tile);
    bool inside = pix.x < pc.width && pix.y < pc.height;
    vec2 pixf = vec2(pix);
    uvec2 range = ranges[tile];
    if (gl_LocalInvocationID.x == 0u) {
        pixels_done = 0u;
        if (range.y > range.x) atomicMax(counts[COUNT_LONGEST_TILE], range.y - range.x);
    }
    barrier();
    bool done = !inside;
    if (done) atomicAdd(pixels_done, 1u);

    float t = 1.0;
    vec3 color = vec3(0.0);
    vec3 normal = vec3(0.0);
    float depth = 0.0, median_depth = 0.0, distortion = 0.0, m1 = 0.0, m2 = 0.0, shift = 0.0;
    uint entry = 0u, last = 0u, median = 0u, blended = 0u, loaded = 0u;
    for (uint start = range.x; start < range.y; start += BATCH) {
        uint load = start + gl_LocalInvocationID.x;
        if (load < range.y) {
            batch[gl_LocalInvocationID.x] = projected[surfel_from_entry[load]];
            ++loaded;
        }
        barrier();
        uint n = min(BATCH, range.y - start);
        for (uint j = 0u; j < n && !done; ++j) {
            ++entry;
            Projected s = batch[j];
            vec3 tw = s.tw_opacity.xyz;
            vec3 k = pixf.x * tw - s.tu_cx.xyz;
            vec3 l = pixf.y * tw - s.tv_cy.xyz;
            vec3 p = cross(k, l);
            if (p.z == 0.0) continue;
            vec2 uv = p.xy / p.z;
            vec2 d = vec2(s.tu_cx.w, s.tv_cy.w) - pixf;
            float rho3d = dot(uv, uv), rho2d = LOWPASS * dot(d, d);
            float rho = min(rho3d, rho2d);
            float z = hit_depth(uv, tw, rho3d <= rho2d);
            if (z < NEAR_PLANE) continue;
            float alpha = min(ALPHA_MAX, s.tw_opacity.w * exp(-0.5 * rho));
            if (alpha < ALPHA_MIN) continue;
            float test_t = t * (1.0 - alpha);
            if (test_t < T_MIN) {
                done = true;
                atomicAdd(pixels_done, 1u);
                break;
            }
            float w = alpha * t;
            // Distortion, docs/method.md §1: one pass with A = 1 - T, M1, M2, on m
            // shifted by the first contributor's (differences are what count).
            float m = FAR_PLANE / (FAR_PLANE - NEAR_PLANE) * (1.0 - NEAR_PLANE / z);
            if (last == 0u) shift = m;
            m -= shift;
            distortion += (m * m * (1.0 - t) + m2 - 2.0 * m * m1) * w;
            m1 += w * m;
            m2 += w * m * m;
            color += w * s.color_radius.rgb;
            normal += w * s.normal_depth.xyz;
            depth += w * z;
            if (t > 0.5) {
                median_depth = z;
                median = entry;
            }
            t = test_t;
            last = entry;
            ++blended;
        }
        barrier();
        if (pixels_done == BATCH) break;
    }
    count_work(FLOPS_EVALUATE * entry + FLOPS_BLEND * blended,
               8u + BYTES_LOAD * loaded + (inside ? BYTES_PIXEL : 0u));
    if (!inside) return;
    uint plane = pc.width * pc.height;
    uint at = pix.y * pc.width + pix.x;
    color += t * pc.background.rgb;
    for (uint c = 0u; c < 3u; ++c) {
        maps[(CH_RED + c) * plane + at] = color[c];
        maps[(CH_NORMAL + c) * plane + at] = normal[c];
    }
    maps[CH_ALPHA * plane + at] = 1.0 - t;
    maps[CH_DEPTH * plane + at] = depth;
    maps[CH_MEDIAN_DEPTH * plane + at] = median_depth;
    maps[CH_DISTORTION * plane + at] = distortion;
    maps[CH_FINAL_T * plane + at] = t;
    maps[CH_M1 * plane + at] = m1;
    maps[CH_M2 * plane + at] = m2;
    maps[CH_M_SHIFT * plane + at] = shift;
    contributors[at] = last;
    contributors[plane + at] = median;
}
