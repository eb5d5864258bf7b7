#version 450
// One workgroup per 16x16 tile, one invocation per PIXELS pixels of a tile
// column, (x, y + q TILE / PIXELS) for q < PIXELS (as in backward.comp: each
// record staged in shared memory then serves PIXELS pixels per load, which
// is what costs on CPU drivers). The tile's depth-ordered surfel list is
// staged in batches of one record per invocation, then a barrier; each pixel
// blends front to back until its transmittance would drop below T_MIN.
// Writes every output plane for in-image pixels plus the last and median
// contributor. The workgroup stops once all its pixels are done (counted in
// shared memory, read only after the batch's closing barrier). Also records
// the longest tile list in counts[2] (the host checks it against loop budgets).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "surfel.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;  // TILE * TILE / PIXELS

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

// PIXELS, BATCH and FOR_PIXEL: raster_push.glsl.
shared Projected batch[BATCH];
shared uint pixels_done;

// One pixel's blend so far.
struct Pixel {
    vec2 at;
    bool inside, done;
    float t, depth, median_depth, distortion, m1, m2, shift;
    vec3 color, normal;
    uint last, median, evaluated, blended;
};

Pixel start_pixel(uvec2 pix) {
    Pixel px;
    px.at = vec2(pix);
    px.inside = pix.x < pc.width && pix.y < pc.height;
    px.done = !px.inside;
    px.t = 1.0;
    px.color = vec3(0.0);
    px.normal = vec3(0.0);
    px.depth = 0.0;
    px.median_depth = 0.0;
    px.distortion = 0.0;
    px.m1 = 0.0;
    px.m2 = 0.0;
    px.shift = 0.0;
    px.last = 0u;
    px.median = 0u;
    px.evaluated = 0u;
    px.blended = 0u;
    return px;
}

// Blends record `entry` (1-based in the tile's list) into a pixel not yet done.
void blend(Projected s, uint entry, inout Pixel px) {
    ++px.evaluated;
    vec3 tw = s.tw_opacity.xyz;
    vec3 k = px.at.x * tw - s.tu_cx.xyz;
    vec3 l = px.at.y * tw - s.tv_cy.xyz;
    vec3 p = cross(k, l);
    if (p.z == 0.0) return;
    vec2 uv = p.xy / p.z;
    vec2 d = vec2(s.tu_cx.w, s.tv_cy.w) - px.at;
    float rho3d = dot(uv, uv), rho2d = LOWPASS * dot(d, d);
    float rho = min(rho3d, rho2d);
    float z = hit_depth(uv, tw, rho3d <= rho2d);
    if (z < NEAR_PLANE) return;
    float alpha = min(ALPHA_MAX, s.tw_opacity.w * exp(-0.5 * rho));
    if (alpha < ALPHA_MIN) return;
    float test_t = px.t * (1.0 - alpha);
    if (test_t < T_MIN) {
        px.done = true;
        return;
    }
    float w = alpha * px.t;
    // Distortion, docs/method.md §1: one pass with A = 1 - T, M1, M2, on m
    // shifted by the first contributor's (differences are what count).
    float m = FAR_PLANE / (FAR_PLANE - NEAR_PLANE) * (1.0 - NEAR_PLANE / z);
    if (px.last == 0u) px.shift = m;
    m -= px.shift;
    px.distortion += (m * m * (1.0 - px.t) + px.m2 - 2.0 * m * px.m1) * w;
    px.m1 += w * m;
    px.m2 += w * m * m;
    px.color += w * s.color_radius.rgb;
    px.normal += w * s.normal_depth.xyz;
    px.depth += w * z;
    if (px.t > 0.5) {
        px.median_depth = z;
        px.median = entry;
    }
    px.t = test_t;
    px.last = entry;
    ++px.blended;
}

void store_pixel(Pixel px) {
    uint plane = pc.width * pc.height;
    uint at = uint(px.at.y) * pc.width + uint(px.at.x);
    vec3 color = px.color + px.t * pc.background.rgb;
    for (uint c = 0u; c < 3u; ++c) {
        maps[(CH_RED + c) * plane + at] = color[c];
        maps[(CH_NORMAL + c) * plane + at] = px.normal[c];
    }
    maps[CH_ALPHA * plane + at] = 1.0 - px.t;
    maps[CH_DEPTH * plane + at] = px.depth;
    maps[CH_MEDIAN_DEPTH * plane + at] = px.median_depth;
    maps[CH_DISTORTION * plane + at] = px.distortion;
    maps[CH_FINAL_T * plane + at] = px.t;
    maps[CH_M1 * plane + at] = px.m1;
    maps[CH_M2 * plane + at] = px.m2;
    maps[CH_M_SHIFT * plane + at] = px.shift;
    contributors[at] = px.last;
    contributors[plane + at] = px.median;
}

void main() {
    uint tile = linear_workgroup();
    uint lid = gl_LocalInvocationID.x;
    uvec2 first = tile_pixel(tile);  // the tile's top TILE / PIXELS rows
    uvec2 range = ranges[tile];
    if (lid == 0u) {
        pixels_done = 0u;
        if (range.y > range.x) atomicMax(counts[COUNT_LONGEST_TILE], range.y - range.x);
    }
    barrier();
    Pixel px[TILE];
    uint done = 0u;
    FOR_PIXEL(q) {
        px[q] = start_pixel(first + uvec2(0u, q * (TILE / PIXELS)));
        done += px[q].done ? 1u : 0u;
    }
    if (done > 0u) atomicAdd(pixels_done, done);

    uint loaded = 0u;
    for (uint start = range.x; start < range.y; start += BATCH) {
        uint load = start + lid;
        if (load < range.y) {
            batch[lid] = projected[surfel_from_entry[load]];
            ++loaded;
        }
        barrier();
        uint n = min(BATCH, range.y - start);
        for (uint j = 0u; j < n && done < PIXELS; ++j) {
            Projected s = batch[j];
            uint newly = 0u;
            FOR_PIXEL(q) {
                if (!px[q].done) {
                    blend(s, start - range.x + j + 1u, px[q]);
                    newly += px[q].done ? 1u : 0u;
                }
            }
            if (newly > 0u) {
                done += newly;
                atomicAdd(pixels_done, newly);
            }
        }
        barrier();
        if (pixels_done == TILE * TILE) break;
    }
    uint evaluated = 0u, blended = 0u, written = 0u;
    FOR_PIXEL(q) {
        evaluated += px[q].evaluated;
        blended += px[q].blended;
        if (px[q].inside) {
            store_pixel(px[q]);
            ++written;
        }
    }
    count_work(FLOPS_EVALUATE * evaluated + FLOPS_BLEND * blended,
               8u + BYTES_LOAD * loaded + BYTES_PIXEL * written);
}
