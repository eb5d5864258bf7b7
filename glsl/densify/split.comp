#version 450
// One invocation per new surfel: split children (kinds 2, 3) move to a
// sample of the parent's Gaussian in its tangent plane (mean + R·(s_u·a,
// s_v·b, 0), a, b ~ N(0, 1) from a hash of (seed, parent, child)) and take
// scales / split_shrink (2DGS's densify_and_split with N = 2).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "surfel.glsl"
#include "densify.glsl"
layout(local_size_x_id = 0) in;

// N = old surfels, M = new_count[0]; the old parameters (world space) and the gathered new ones,
// of which split children's means and log-scales are overwritten.
layout(set = 0, binding = 0) readonly buffer OldMeans { float old_means[]; };          // [N, 3]
layout(set = 0, binding = 1) readonly buffer OldQuats { vec4 old_quats[]; };           // [N] (w, x, y, z)
layout(set = 0, binding = 2) readonly buffer OldLogScales { vec2 old_log_scales[]; };  // [N]
layout(set = 0, binding = 3) buffer NewMeans { float new_means[]; };                   // [M, 3]
layout(set = 0, binding = 4) buffer NewLogScales { vec2 new_log_scales[]; };           // [M]
layout(set = 0, binding = 5) readonly buffer Sources { uint sources[]; };   // [M] old index (expand.comp)
layout(set = 0, binding = 6) readonly buffer Kinds { uint kinds[]; };       // [M] KIND_*
layout(set = 0, binding = 7) readonly buffer NewCount { uint new_count[]; };  // [1] M
WORK_COUNTERS(8)
layout(push_constant) uniform Push { uint seed; float split_shrink; } pc;

uint pcg_hash(uint v) {
    uint state = v * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

float uniform01(uint v) { return (float(pcg_hash(v) >> 8u) + 0.5) / 16777216.0; }

void main() {
    uint j = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (j >= new_count[0] || kinds[j] < KIND_SPLIT_0) return;
    uint parent = sources[j];
    uint key = pcg_hash(pc.seed ^ pcg_hash(parent * 2u + (kinds[j] - KIND_SPLIT_0)));
    // Box-Muller: two independent standard normals.
    float r = sqrt(-2.0 * log(uniform01(key)));
    float phi = 6.28318530718 * uniform01(key + 1u);
    vec2 ab = r * vec2(cos(phi), sin(phi));
    mat3 rot = quat_to_rotation(normalize(old_quats[parent]));
    vec2 s = exp(old_log_scales[parent]);
    vec3 mean = vec3(old_means[3u * parent], old_means[3u * parent + 1u], old_means[3u * parent + 2u]);
    vec3 moved = mean + rot * vec3(s.x * ab.x, s.y * ab.y, 0.0);
    for (uint k = 0u; k < 3u; ++k) new_means[3u * j + k] = moved[k];
    new_log_scales[j] = old_log_scales[parent] - log(pc.split_shrink);
    // Work (work.glsl): Box-Muller, the rotation and the offset mean (~70);
    // kind, source, quaternion, scales and mean read, mean and scales written.
    count_work(70u, 8u + 16u + 8u + 12u + 12u + 8u);
}
