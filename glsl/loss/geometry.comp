#version 450
// One invocation per pixel: the geometry and mask losses (docs/method.md §2) and
// their gradients into v_maps. Normal consistency: 1 - N·(n_d·alpha) with N
// the rendered normal, n_d the normal of the back-projected depth map (central
// differences, facing the camera, zero on the border), alpha detached;
// writes dL/dN and stores dL/d(dx), dL/d(dy) in `dpoints` (6 planes) for
// depth_grad.comp. Mask: |alpha - mask|. Distortion: the rendered plane.
// Losses (means) are added to loss[1] (normal), loss[2] (mask), loss[3]
// (distortion); weights apply to the gradients only.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_shader_atomic_float : require
#include "common.glsl"
#include "work.glsl"
#include "surfel.glsl"
#include "loss_layout.glsl"
layout(local_size_x_id = 0) in;

// n = H*W pixels, every image buffer planar.
layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };      // [14, H, W] raster planes CH_*
layout(set = 0, binding = 1) readonly buffer Target { float target[]; };  // [4, H, W]; reads TARGET_MASK
// [10, H, W] dL/d(raster plane): overwrites CH_ALPHA .. CH_DISTORTION (depth_grad.comp then adds);
// photometric_grad.comp writes RGB
layout(set = 0, binding = 2) writeonly buffer VMaps { float v_maps[]; };
layout(set = 0, binding = 3) writeonly buffer DPoints { float dpoints[]; };  // [DPOINTS_PLANES, H, W]
layout(set = 0, binding = 4) buffer Loss { float loss[]; };  // [slot::COUNT], += slots 1..3 (LOSS_*)
WORK_COUNTERS(5)
#include "loss_push.glsl"

float depth_at(uint p, uint n) {
    if (pc.median_depth != 0u) return maps[CH_MEDIAN_DEPTH * n + p];
    float a = maps[CH_ALPHA * n + p];
    return a > 1e-6 ? maps[CH_DEPTH * n + p] / a : 0.0;
}

vec3 point_at(uint x, uint y, uint n) {
    vec2 uv = (vec2(x, y) + 0.5 - pc.intrinsics.zw) / pc.intrinsics.xy;
    return vec3(uv, 1.0) * depth_at(y * pc.width + x, n);
}

void main() {
    uint p = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint n = pixel_count();
    float normal_loss = 0.0, mask_loss = 0.0, distortion = 0.0;
    if (p < n) {
        float inv = 1.0 / float(n);
        uint x = p % pc.width, y = p / pc.width;
        float alpha = maps[CH_ALPHA * n + p];
        vec3 nr = vec3(maps[CH_NORMAL * n + p], maps[(CH_NORMAL + 1u) * n + p], maps[(CH_NORMAL + 2u) * n + p]);
        vec3 v_n = vec3(0.0), v_dx = vec3(0.0), v_dy = vec3(0.0);
        if (x == 0u || y == 0u || x + 1u == pc.width || y + 1u == pc.height) {
            normal_loss = inv;
        } else {
            vec3 dx = point_at(x + 1u, y, n) - point_at(x - 1u, y, n);
            vec3 dy = point_at(x, y + 1u, n) - point_at(x, y - 1u, n);
            vec3 c = cross(dx, dy);
            float len = length(c);
            vec3 nd = len > 1e-20 ? -c / len : vec3(0.0);
            normal_loss = (1.0 - alpha * dot(nr, nd)) * inv;
            v_n = -pc.normal_weight * alpha * nd * inv;
            if (len > 1e-20) {
                vec3 g = -pc.normal_weight * alpha * nr * inv;  // dL/dn_d
                vec3 u = c / len;
                vec3 v_c = -(g - u * dot(u, g)) / len;
                v_dx = cross(dy, v_c);
                v_dy = cross(v_c, dx);
            }
        }
        for (uint k = 0u; k < 3u; ++k) {
            v_maps[(CH_NORMAL + k) * n + p] = v_n[k];
            dpoints[k * n + p] = v_dx[k];  // DPOINTS_DX (plane 0)
            dpoints[(DPOINTS_DY + k) * n + p] = v_dy[k];
        }
        float v_alpha = 0.0;
        if (pc.use_mask != 0u) {
            float d = alpha - target[TARGET_MASK * n + p];
            mask_loss = abs(d) * inv;
            v_alpha = pc.mask_weight * sign(d) * inv;
        }
        v_maps[CH_ALPHA * n + p] = v_alpha;
        v_maps[CH_DEPTH * n + p] = 0.0;
        v_maps[CH_MEDIAN_DEPTH * n + p] = 0.0;
        v_maps[CH_DISTORTION * n + p] = pc.distortion_weight * inv;
        distortion = maps[CH_DISTORTION * n + p] * inv;
    }
    // Work (work.glsl): four points from depth, two differences, the cross
    // product, its normalisation, the loss and the back-propagated
    // differences (~90); the planes and target read (8 floats plus 4 of
    // depth each for 4 neighbours), 12 gradients written.
    if (p < n) count_work(90u, 4u * (8u + 16u + 12u));
    vec3 sums = subgroupAdd(vec3(normal_loss, mask_loss, distortion));
    if (subgroupElect()) {
        atomicAdd(loss[LOSS_NORMAL], sums.x);
        atomicAdd(loss[LOSS_MASK], sums.y);
        atomicAdd(loss[LOSS_DISTORTION], sums.z);
    }
}
