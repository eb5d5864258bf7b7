#version 450
// One invocation per allocated voxel: projects the voxel centre into one
// rendered view and folds the view's depth into the truncated signed
// distance (running weighted mean, weight 1 per view) and its colour into
// the voxel's colour. Pixels with alpha < 0.5 carry no depth (2DGS's mask)
// and leave voxels as they are; so do voxels further than the truncation
// behind the surface. Signed distance along the optical axis: depth - z,
// divided by the truncation and clamped to 1 in front.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

// One view's rendered planes, H x W = pc.height x pc.dims.w; voxel buffers per slot, x fastest in a block.
layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };     // [planes, H, W] splat::channel
layout(set = 0, binding = 1) readonly buffer Blocks { uvec4 blocks[]; }; // [slots] block coordinates (xyz, 0)
layout(set = 0, binding = 2) buffer Tsdf { float tsdf[]; };              // [slots, BLOCK^3] sdf / trunc, mean
layout(set = 0, binding = 3) buffer Weight { float weight[]; };          // [slots, BLOCK^3] views folded in
layout(set = 0, binding = 4) buffer Colour { uint colour[]; };           // [slots, BLOCK^3] RGBA8, mean
#include "tsdf.glsl"

void main() {
    uint v = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (v >= blocks.length() * BLOCK_VOXELS) return;
    uint l = v % BLOCK_VOXELS;
    uvec3 voxel = blocks[v / BLOCK_VOXELS].xyz * BLOCK + uvec3(l % BLOCK, (l / BLOCK) % BLOCK, l / (BLOCK * BLOCK));
    vec4 p = vec4(pc.origin.xyz + pc.origin.w * (vec3(voxel) + 0.5), 1.0);
    vec3 c = vec3(dot(pc.row0, p), dot(pc.row1, p), dot(pc.row2, p));
    if (c.z <= 1e-6) return;
    float u = pc.intrinsics.x * c.x / c.z + pc.intrinsics.z;
    float w = pc.intrinsics.y * c.y / c.z + pc.intrinsics.w;
    if (u < 0.0 || w < 0.0 || u >= float(pc.dims.w) || w >= float(pc.height)) return;
    uint pixels = pc.dims.w * pc.height;
    uint px = uint(w) * pc.dims.w + uint(u);
    float depth = surface_depth(px);
    if (depth <= 0.0) return;
    float sdf = depth - c.z;
    if (sdf < -pc.trunc) return;
    float d = min(1.0, sdf / pc.trunc);
    float w0 = weight[v];
    float w1 = w0 + 1.0;
    tsdf[v] = (tsdf[v] * w0 + d) / w1;
    weight[v] = w1;
    vec3 rgb = clamp(vec3(maps[px], maps[pixels + px], maps[2u * pixels + px]), 0.0, 1.0);
    vec4 old = unpackUnorm4x8(colour[v]);
    colour[v] = packUnorm4x8(vec4((old.rgb * w0 + rgb) / w1, 1.0));
}
