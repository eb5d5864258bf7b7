#version 450
// One invocation per pixel of one rendered view: marks the TSDF blocks the
// view's truncation band passes through there, i.e. every block meeting the
// box of the pixel's frustum between depth - trunc and depth + trunc (plus
// a voxel, so that each observed voxel's marching-cube neighbours are
// there). Marks are 1 in `block_slot`; the host turns them into slots.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

// One view's rendered planes, H x W = pc.height x pc.dims.w; B* = blocks along each axis (dims / BLOCK).
layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };     // [planes, H, W] splat::channel
layout(set = 0, binding = 1) buffer BlockSlot { uint block_slot[]; };    // [Bz, By, Bx] set to 1 where marked
#include "tsdf.glsl"

// World position of camera-space point c: R^T (c - t).
vec3 to_world(vec3 c) {
    vec3 d = c - vec3(pc.row0.w, pc.row1.w, pc.row2.w);
    return d.x * pc.row0.xyz + d.y * pc.row1.xyz + d.z * pc.row2.xyz;
}

void main() {
    uint px = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (px >= pc.dims.w * pc.height) return;
    float depth = surface_depth(px);
    if (depth <= 0.0) return;
    vec2 pixel = vec2(px % pc.dims.w, px / pc.dims.w);
    vec3 lo = vec3(1e30), hi = vec3(-1e30);
    for (uint c = 0u; c < 8u; ++c) {
        vec2 corner = pixel + vec2(c & 1u, (c >> 1u) & 1u);
        float z = max(depth + ((c & 4u) != 0u ? pc.trunc : -pc.trunc), 1e-6);
        vec3 p = to_world(vec3((corner - pc.intrinsics.zw) / pc.intrinsics.xy * z, z));
        lo = min(lo, p);
        hi = max(hi, p);
    }
    float voxel = pc.origin.w;
    // Voxel centres origin + voxel (i + 0.5) within a voxel of the box.
    ivec3 first = ivec3(floor((lo - pc.origin.xyz) / voxel - 1.5));
    ivec3 last = ivec3(ceil((hi - pc.origin.xyz) / voxel + 0.5));
    ivec3 blocks = ivec3(pc.dims.xyz / BLOCK);
    ivec3 b0 = clamp(first / int(BLOCK), ivec3(0), blocks - 1);
    ivec3 b1 = clamp(last / int(BLOCK), ivec3(0), blocks - 1);
    if (any(lessThan(last, ivec3(0))) || any(greaterThanEqual(first, ivec3(pc.dims.xyz)))) return;
    for (int z = b0.z; z <= b1.z; ++z)
        for (int y = b0.y; y <= b1.y; ++y)
            for (int x = b0.x; x <= b1.x; ++x)
                block_slot[(z * blocks.y + y) * blocks.x + x] = 1u;
}
