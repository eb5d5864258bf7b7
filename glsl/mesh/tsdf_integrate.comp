#version 450
// One invocation per voxel: projects the voxel centre into one rendered view
// and folds the view's depth into the truncated signed distance (running
// weighted mean, weight 1 per view) and its colour into the voxel's colour.
// Pixels with alpha < 0.5 carry no depth (2DGS's mask) and leave voxels as
// they are; so do voxels further than the truncation behind the surface.
// Signed distance along the optical axis: depth - z, divided by the
// truncation and clamped to 1 in front.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };  // splat::channel planes
layout(set = 0, binding = 1) buffer Tsdf { float tsdf[]; };
layout(set = 0, binding = 2) buffer Weight { float weight[]; };
layout(set = 0, binding = 3) buffer Colour { uint colour[]; };        // RGBA8, running mean

layout(push_constant) uniform Push {
    vec4 row0;        // world-to-camera rows: rotation xyz, translation w
    vec4 row1;
    vec4 row2;
    vec4 intrinsics;  // fx, fy, cx, cy
    vec4 origin;      // corner of voxel (0, 0, 0); w = voxel size
    uvec4 dims;       // voxels along x, y, z; w = image width
    uint height;
    float trunc;
    uint expected_depth;  // 0: median depth plane, 1: sum w z / alpha
    uint pad;
} pc;

const uint ALPHA = 3u, DEPTH = 4u, MEDIAN_DEPTH = 5u;

void main() {
    uint v = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint nx = pc.dims.x, ny = pc.dims.y, nz = pc.dims.z;
    if (v >= nx * ny * nz) return;
    uint i = v % nx, j = (v / nx) % ny, k = v / (nx * ny);
    vec4 p = vec4(pc.origin.xyz + pc.origin.w * (vec3(i, j, k) + 0.5), 1.0);
    vec3 c = vec3(dot(pc.row0, p), dot(pc.row1, p), dot(pc.row2, p));
    if (c.z <= 1e-6) return;
    float u = pc.intrinsics.x * c.x / c.z + pc.intrinsics.z;
    float w = pc.intrinsics.y * c.y / c.z + pc.intrinsics.w;
    if (u < 0.0 || w < 0.0 || u >= float(pc.dims.w) || w >= float(pc.height)) return;
    uint pixels = pc.dims.w * pc.height;
    uint px = uint(w) * pc.dims.w + uint(u);
    float alpha = maps[ALPHA * pixels + px];
    if (alpha < 0.5) return;
    float depth = pc.expected_depth == 1u ? maps[DEPTH * pixels + px] / alpha : maps[MEDIAN_DEPTH * pixels + px];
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
