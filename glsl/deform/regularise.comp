#version 450
// One invocation per plane float (level, plane, texel, channel): adds the
// gradient of the plane regularisers (4DGaussians; docs/method.md §3) to v_planes and
// the loss to loss[0] (subgroup sum, one atomic per subgroup):
// smoothness = mean over a plane of the squared second difference along its
// height axis (spatial weight for xy/xz/yz, time weight for xt/yt/zt), plus
// the L1 weight times mean |1 - P| over the time planes.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_shader_atomic_float : require
#include "common.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;

// The field's plane array: pc.total floats, every level's six planes (layout in field.glsl).
layout(set = 0, binding = 0) readonly buffer Planes { float planes[]; };  // [total]
layout(set = 0, binding = 1) buffer VPlanes { float v_planes[]; };        // [total] dL/dplanes, +=
layout(set = 0, binding = 2) buffer Loss { float loss[]; };  // [1] the regulariser loss, += (its own buffer)
WORK_COUNTERS(3)
layout(push_constant) uniform Push {
    uvec4 spatial_res;
    uint time_res;
    uint channels;
    uint levels;
    uint total;  // floats in all planes
    float spatial_weight;
    float time_weight;
    float l1_weight;
} pc;

uvec2 plane_axes(uint p) {
    const uvec2 axes[6] = uvec2[6](uvec2(0, 1), uvec2(0, 2), uvec2(0, 3), uvec2(1, 2), uvec2(1, 3), uvec2(2, 3));
    return axes[p];
}

uint axis_res(uint level, uint axis) {
    return axis == 3u ? pc.time_res : pc.spatial_res[level];
}

void main() {
    uint e = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    float my_loss = 0.0;
    if (e < pc.total) {
        // Find the plane holding float e.
        uint offset = 0u, w = 0u, h = 0u, plane = 0u;
        for (uint l = 0u; l < pc.levels; ++l) {
            for (uint q = 0u; q < 6u; ++q) {
                uvec2 ax = plane_axes(q);
                uint pw = axis_res(l, ax.x), ph = axis_res(l, ax.y);
                uint size = pw * ph * pc.channels;
                if (e >= offset && e < offset + size && h == 0u) { w = pw; h = ph; plane = q; }
                if (h == 0u) offset += size;
            }
        }
        uint local = e - offset;
        uint j = local / (w * pc.channels);  // row along the height axis
        uint row = w * pc.channels;           // floats per row
        bool time_plane = plane_axes(plane).y == 3u;
        float smooth_w = time_plane ? pc.time_weight : pc.spatial_weight;
        float grad = 0.0;
        if (h >= 3u) {
            float count = float(pc.channels * w * (h - 2u));
            // Second differences centred at rows j-1, j, j+1 that include this float.
            for (int di = -1; di <= 1; ++di) {
                int centre = int(j) + di;
                if (centre < 1 || centre > int(h) - 2) continue;
                uint at = offset + uint(centre) * row + (local % row);
                float d = planes[at + row] - 2.0 * planes[at] + planes[at - row];
                grad += smooth_w * 2.0 * d * (di == 0 ? -2.0 : 1.0) / count;
                if (di == 0) my_loss += smooth_w * d * d / count;
            }
        }
        if (time_plane) {
            float count = float(pc.channels * w * h);
            float d = planes[e] - 1.0;
            grad += pc.l1_weight * sign(d) / count;
            my_loss += pc.l1_weight * abs(d) / count;
        }
        if (grad != 0.0) v_planes[e] += grad;
        // Work (work.glsl): up to three second differences and their
        // gradients, the time-plane L1 (~30); 4 floats read, 1 updated.
        count_work(30u, 24u);
    }
    float sum = subgroupAdd(my_loss);
    if (subgroupElect() && sum != 0.0) atomicAdd(loss[0], sum);
}
