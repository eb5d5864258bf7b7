// The narrow-band TSDF's layout and push constants, shared by its kernels
// (src/mesh/tsdf.rs). Voxels live in blocks of BLOCK^3, allocated only where
// rendered depth lands: `block_slot[b]` (blocks x fastest) is the block's
// slot + 1, 0 where it is not allocated; voxel `l` of slot `s` (x fastest
// within the block) is at s * BLOCK^3 + l in the voxel buffers.
#ifndef TSDF_GLSL
#define TSDF_GLSL

const uint BLOCK = 8u;
const uint BLOCK_VOXELS = BLOCK * BLOCK * BLOCK;
const uint ALPHA = 3u, DEPTH = 4u, MEDIAN_DEPTH = 5u;  // splat::channel planes

layout(push_constant) uniform Push {
    vec4 row0;        // world-to-camera rows: rotation xyz, translation w
    vec4 row1;
    vec4 row2;
    vec4 intrinsics;  // fx, fy, cx, cy
    vec4 origin;      // corner of voxel (0, 0, 0); w = voxel size
    uvec4 dims;       // voxels along x, y, z (multiples of BLOCK); w = image width
    uint height;
    float trunc;
    uint expected_depth;  // 0: median depth plane, 1: sum w z / alpha
    uint pad;
} pc;

// The view's surface depth at pixel `px` (0 where alpha < 0.5: 2DGS's mask).
float surface_depth(uint px) {
    uint pixels = pc.dims.w * pc.height;
    float alpha = maps[ALPHA * pixels + px];
    if (alpha < 0.5) return 0.0;
    return pc.expected_depth == 1u ? maps[DEPTH * pixels + px] / alpha : maps[MEDIAN_DEPTH * pixels + px];
}

#endif
