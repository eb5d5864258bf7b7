#version 450
// One invocation per surfel, S = workgroup-size surfels per workgroup. Part
// PART_ALL (5) does everything in one pass. Where that would near lavapipe's
// budget of 65535 loop iterations per invocation (wide MLPs), the host runs
// five parts instead (pc.part): parts 0..3 one decoder head each (its weight
// gradients), part 4 the trunk, the planes and the canonical gradients, each
// recomputing the forward it needs.
// Back-propagates dL/d(deformed mean, quaternion, log-scales, logit) through
// the opacity mode, the heads, the trunk, the plane products and the
// bilinear samples. Canonical gradients are ADDED per surfel (no contention).
// Plane gradients go straight to float atomics (texels rarely collide). MLP
// weight gradients are outer products summed over surfels: each layer stages
// every surfel's (output delta, input activation) in shared memory, the
// workgroup sums over its S surfels and issues one atomic per weight, S times
// fewer than per surfel. The host picks S so S x (outs + ins) fits STAGE.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_atomic_float : require
#include "common.glsl"
#include "field.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Planes { float planes[]; };
layout(set = 0, binding = 1) readonly buffer Mlp { float mlp[]; };
layout(set = 0, binding = 2) readonly buffer Means { float means[]; };
layout(set = 0, binding = 3) readonly buffer OpacityLogits { float opacity_logits[]; };
layout(set = 0, binding = 4) readonly buffer VOutMeans { float v_out_means[]; };
layout(set = 0, binding = 5) readonly buffer VOutQuats { vec4 v_out_quats[]; };
layout(set = 0, binding = 6) readonly buffer VOutLogScales { vec2 v_out_log_scales[]; };
layout(set = 0, binding = 7) readonly buffer VOutOpacityLogits { float v_out_opacity_logits[]; };
layout(set = 0, binding = 8) buffer VMeans { float v_means[]; };
layout(set = 0, binding = 9) buffer VQuats { vec4 v_quats[]; };
layout(set = 0, binding = 10) buffer VLogScales { vec2 v_log_scales[]; };
layout(set = 0, binding = 11) buffer VOpacityLogits { float v_opacity_logits[]; };
layout(set = 0, binding = 12) buffer VPlanes { float v_planes[]; };
layout(set = 0, binding = 13) buffer VMlp { float v_mlp[]; };

const uint STAGE = 8192u;
const uint PART_ALL = 5u;
shared float stage[STAGE];

float feat[MAX_WIDTH];
float a1[MAX_WIDTH];  // relu(h0)
float z1[MAX_WIDTH];  // a head's pre-activations, then dL/dz1
float v_h0[MAX_WIDTH];

// Sums the staged outer products over the workgroup's surfels into v_mlp.
// Surfel s staged [outs deltas][ins activations] at s * (outs + ins).
void accumulate(uint w_at, uint b_at, uint outs, uint ins) {
    barrier();
    uint groups = gl_WorkGroupSize.x, stride = outs + ins, lid = gl_LocalInvocationID.x;
    for (uint e = lid; e < outs * ins; e += groups) {
        uint o = e / ins, i = outs + e - o * ins;
        float sum = 0.0;
        for (uint s = 0u; s < groups; s += 4u) {
            uint a = s * stride;
            sum += stage[a + o] * stage[a + i] + stage[a + stride + o] * stage[a + stride + i]
                 + stage[a + 2u * stride + o] * stage[a + 2u * stride + i]
                 + stage[a + 3u * stride + o] * stage[a + 3u * stride + i];
        }
        if (sum != 0.0) atomicAdd(v_mlp[w_at + e], sum);
    }
    for (uint o = lid; o < outs; o += groups) {
        float sum = 0.0;
        for (uint s = 0u; s < groups; ++s) sum += stage[s * stride + o];
        if (sum != 0.0) atomicAdd(v_mlp[b_at + o], sum);
    }
    barrier();
}

// Features and relu(trunk) of this surfel (zeros when not live).
void recompute_trunk(bool live, vec4 g) {
    uint c = pc.channels, w = pc.width, f = feature_width();
    for (uint k = 0u; k < f; ++k) feat[k] = live ? 1.0 : 0.0;
    if (live) {
        for (uint level = 0u; level < pc.levels; ++level) {
            for (uint p = 0u; p < 6u; ++p) {
                Sample s = plane_sample(level, p, g);
                for (uint k = 0u; k < c; ++k) {
                    vec4 v = vec4(planes[s.corner.x + k], planes[s.corner.y + k], planes[s.corner.z + k], planes[s.corner.w + k]);
                    feat[level * c + k] *= dot(s.weight, v);
                }
            }
        }
    }
    for (uint o = 0u; o < w; ++o) {
        float z = mlp[trunk_b() + o];
        for (uint k = 0u; k < f; k += 4u) z += DOT4(mlp, o * f + k, feat, k);
        a1[o] = live ? max(z, 0.0) : 0.0;
    }
}

// Head h's pre-activations into z1; returns its outputs.
vec4 head_forward(uint h) {
    uint w = pc.width, w1 = head_w1(h), b1 = head_b1(h), w2 = head_w2(h), b2 = head_b2(h);
    vec4 out_h = vec4(0.0);
    for (uint j = 0u; j < HEAD_OUT[h]; ++j) out_h[j] = mlp[b2 + j];
    for (uint k = 0u; k < w; ++k) {
        float z = mlp[b1 + k];
        for (uint i = 0u; i < w; i += 4u) z += DOT4(mlp, w1 + k * w + i, a1, i);
        z1[k] = z;
        float a2 = max(z, 0.0);
        out_h.x += mlp[w2 + k] * a2;
        if (HEAD_OUT[h] > 1u) out_h.y += mlp[w2 + w + k] * a2;
        if (HEAD_OUT[h] > 2u) out_h.z += mlp[w2 + 2u * w + k] * a2;
        if (HEAD_OUT[h] > 3u) out_h.w += mlp[w2 + 3u * w + k] * a2;
    }
    return out_h;
}

// dL/d(head outputs), and dL/do of the opacity mode in .y of the second value.
vec4 head_delta(uint h, uint n, bool live, vec4 out_h, out float d_o) {
    d_o = 0.0;
    if (!live) return vec4(0.0);
    if (h == 0u) return vec4(v_out_means[3u * n], v_out_means[3u * n + 1u], v_out_means[3u * n + 2u], 0.0);
    if (h == 1u) return v_out_quats[n];
    if (h == 2u) return vec4(v_out_log_scales[n], 0.0, 0.0);
    vec3 op = apply_opacity(opacity_logits[n], out_h.x);
    d_o = op.y;
    return vec4(v_out_opacity_logits[n] * op.z, 0.0, 0.0, 0.0);
}

// z1 becomes dL/dz1 from the head's output deltas.
void head_backward(uint h, vec4 d_out) {
    uint w = pc.width, w2 = head_w2(h);
    for (uint k = 0u; k < w; ++k) {
        float va = mlp[w2 + k] * d_out.x;
        if (HEAD_OUT[h] > 1u) va += mlp[w2 + w + k] * d_out.y;
        if (HEAD_OUT[h] > 2u) va += mlp[w2 + 2u * w + k] * d_out.z;
        if (HEAD_OUT[h] > 3u) va += mlp[w2 + 3u * w + k] * d_out.w;
        z1[k] = z1[k] > 0.0 ? va : 0.0;
    }
}

void main() {
    uint lid = gl_LocalInvocationID.x;
    uint n = linear_workgroup() * gl_WorkGroupSize.x + lid;
    bool live = n < pc.count;
    uint c = pc.channels, w = pc.width, f = feature_width();
    vec3 mean = vec3(0.0);
    vec4 g = vec4(0.0);
    if (live) {
        mean = vec3(means[3u * n], means[3u * n + 1u], means[3u * n + 2u]);
        g = field_coords(mean);
    }
    recompute_trunk(live, g);
    float d_o;
    if (pc.part < 4u) {
        uint h = pc.part, outs = HEAD_OUT[h];
        vec4 out_h = head_forward(h);
        vec4 d_out = head_delta(h, n, live, out_h, d_o);
        uint stride = outs + w;  // layer 2: d = d_out, a = relu(z1)
        for (uint j = 0u; j < outs; ++j) stage[lid * stride + j] = d_out[j];
        for (uint k = 0u; k < w; ++k) stage[lid * stride + outs + k] = live ? max(z1[k], 0.0) : 0.0;
        accumulate(head_w2(h), head_b2(h), outs, w);
        head_backward(h, d_out);
        for (uint k = 0u; k < w; ++k) {  // layer 1: d = dL/dz1, a = relu(h0)
            stage[lid * 2u * w + k] = z1[k];
            stage[lid * 2u * w + w + k] = a1[k];
        }
        accumulate(head_w1(h), head_b1(h), w, w);
        return;
    }
    // Part 4 (and PART_ALL): dL/dh0 from all heads, then the trunk, planes
    // and canonical gradients; PART_ALL also sums the heads' weight gradients.
    bool all = pc.part == PART_ALL;
    for (uint i = 0u; i < w; ++i) v_h0[i] = 0.0;
    for (uint h = 0u; h < 4u; ++h) {
        vec4 out_h = head_forward(h);
        float d_o_h;
        vec4 d_out = head_delta(h, n, live, out_h, d_o_h);
        if (h == 3u) d_o = d_o_h;
        uint outs = HEAD_OUT[h];
        if (all) {  // uniform: every invocation reaches the barriers
            uint stride = outs + w;
            for (uint j = 0u; j < outs; ++j) stage[lid * stride + j] = d_out[j];
            for (uint k = 0u; k < w; ++k) stage[lid * stride + outs + k] = live ? max(z1[k], 0.0) : 0.0;
            accumulate(head_w2(h), head_b2(h), outs, w);
        }
        head_backward(h, d_out);
        if (all) {
            for (uint k = 0u; k < w; ++k) {
                stage[lid * 2u * w + k] = z1[k];
                stage[lid * 2u * w + w + k] = a1[k];
            }
            accumulate(head_w1(h), head_b1(h), w, w);
        }
        uint w1 = head_w1(h);
        for (uint k = 0u; k < w; ++k) {
            float vz = z1[k];
            if (vz == 0.0) continue;
            for (uint i = 0u; i < w; i += 4u) {
                v_h0[i] += mlp[w1 + k * w + i] * vz;
                v_h0[i + 1u] += mlp[w1 + k * w + i + 1u] * vz;
                v_h0[i + 2u] += mlp[w1 + k * w + i + 2u] * vz;
                v_h0[i + 3u] += mlp[w1 + k * w + i + 3u] * vz;
            }
        }
    }
    for (uint i = 0u; i < w; ++i) if (a1[i] <= 0.0) v_h0[i] = 0.0;
    for (uint o = 0u; o < w; ++o) stage[lid * (w + f) + o] = v_h0[o];  // trunk: d = dL/dh0, a = features
    for (uint k = 0u; k < f; ++k) stage[lid * (w + f) + w + k] = feat[k];
    accumulate(0u, trunk_b(), w, f);
    if (!live) return;
    for (uint k = 0u; k < f; ++k) z1[k] = 0.0;  // now dL/dfeat
    for (uint o = 0u; o < w; ++o) {
        float vh = v_h0[o];
        if (vh == 0.0) continue;
        for (uint k = 0u; k < f; k += 4u) {
            z1[k] += mlp[o * f + k] * vh;
            z1[k + 1u] += mlp[o * f + k + 1u] * vh;
            z1[k + 2u] += mlp[o * f + k + 2u] * vh;
            z1[k + 3u] += mlp[o * f + k + 3u] * vh;
        }
    }
    // Planes and coordinates: product rule over each level's six samples.
    vec4 v_coord = vec4(0.0);
    for (uint level = 0u; level < pc.levels; ++level) {
        Sample s[6];
        for (uint p = 0u; p < 6u; ++p) s[p] = plane_sample(level, p, g);
        for (uint k = 0u; k < c; ++k) {
            vec4 corners[6];
            float val[6];
            for (uint p = 0u; p < 6u; ++p) {
                corners[p] = vec4(planes[s[p].corner.x + k], planes[s[p].corner.y + k], planes[s[p].corner.z + k], planes[s[p].corner.w + k]);
                val[p] = dot(s[p].weight, corners[p]);
            }
            float v_f = z1[level * c + k];
            if (v_f == 0.0) continue;
            for (uint p = 0u; p < 6u; ++p) {
                float others = 1.0;
                for (uint q = 0u; q < 6u; ++q) if (q != p) others *= val[q];
                float v_val = v_f * others;
                atomicAdd(v_planes[s[p].corner.x + k], v_val * s[p].weight.x);
                atomicAdd(v_planes[s[p].corner.y + k], v_val * s[p].weight.y);
                atomicAdd(v_planes[s[p].corner.z + k], v_val * s[p].weight.z);
                atomicAdd(v_planes[s[p].corner.w + k], v_val * s[p].weight.w);
                uvec2 ax = plane_axes(p);
                v_coord[ax.x] += v_val * dot(s[p].dweight_a, corners[p]);
                v_coord[ax.y] += v_val * dot(s[p].dweight_b, corners[p]);
            }
        }
    }
    vec3 v_mean = v_coord.xyz * 2.0 / (pc.aabb_max.xyz - pc.aabb_min.xyz);
    v_mean += vec3(v_out_means[3u * n], v_out_means[3u * n + 1u], v_out_means[3u * n + 2u]);
    for (uint k = 0u; k < 3u; ++k) v_means[3u * n + k] += v_mean[k];
    v_quats[n] += v_out_quats[n];
    v_log_scales[n] += v_out_log_scales[n];
    v_opacity_logits[n] += v_out_opacity_logits[n] * d_o;
}
