#version 450
// One invocation per pixel q: gathers dL/d(back-projected point at q) from
// the neighbours' stored dL/d(dx), dL/d(dy) (geometry.comp), turns it into
// dL/d(depth at q) and adds it to the depth the normals came from: the
// median-depth plane, or Σw·z and alpha of the expected depth Σw·z / alpha.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "surfel.glsl"
#include "loss_layout.glsl"
layout(local_size_x_id = 0) in;

// n = H*W pixels, every image buffer planar.
layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };        // [14, H, W] raster planes CH_*
layout(set = 0, binding = 1) readonly buffer DPoints { float dpoints[]; };  // [DPOINTS_PLANES, H, W]
// [10, H, W] dL/d(raster plane): += into CH_MEDIAN_DEPTH, or CH_DEPTH and CH_ALPHA
layout(set = 0, binding = 2) buffer VMaps { float v_maps[]; };
WORK_COUNTERS(3)
#include "loss_push.glsl"

vec3 stored(uint plane0, int x, int y, uint n) {
    if (x < 0 || y < 0 || x >= int(pc.width) || y >= int(pc.height)) return vec3(0.0);
    uint p = uint(y) * pc.width + uint(x);
    return vec3(dpoints[plane0 * n + p], dpoints[(plane0 + 1u) * n + p], dpoints[(plane0 + 2u) * n + p]);
}

void main() {
    uint p = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint n = pixel_count();
    if (p >= n) return;
    // Work (work.glsl): the four stored vec3 read and combined, the ray, the
    // dot and the chain rule; the planes read and the gradients updated.
    count_work(30u, 72u);
    int x = int(p % pc.width), y = int(p / pc.width);
    // dx(x') = P(x'+1) - P(x'-1): P(x) enters dx(x-1) with + and dx(x+1) with -.
    vec3 v_point = stored(DPOINTS_DX, x - 1, y, n) - stored(DPOINTS_DX, x + 1, y, n)
                 + stored(DPOINTS_DY, x, y - 1, n) - stored(DPOINTS_DY, x, y + 1, n);
    vec2 uv = (vec2(x, y) + 0.5 - pc.intrinsics.zw) / pc.intrinsics.xy;
    float v_depth = dot(v_point, vec3(uv, 1.0));
    if (pc.median_depth != 0u) {
        v_maps[CH_MEDIAN_DEPTH * n + p] += v_depth;
    } else {
        float a = maps[CH_ALPHA * n + p];
        if (a > 1e-6) {
            v_maps[CH_DEPTH * n + p] += v_depth / a;
            v_maps[CH_ALPHA * n + p] += -v_depth * maps[CH_DEPTH * n + p] / (a * a);
        }
    }
}
