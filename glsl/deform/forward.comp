#version 450
// One invocation per surfel: samples the six planes of every level at the
// canonical mean and time t, multiplies them per level into the feature
// vector, runs the MLP (trunk, then four ReLU heads) and writes the deformed
// mean, quaternion, log-scales and opacity logit; for training, also the
// activations the backward reads (act_at, field.glsl) instead of recomputing.
// Every invocation reads the same MLP weights, four at a time, from uniform
// blocks (MLP4, field.glsl).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "field.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Planes { vec4 planes4[]; };
layout(set = 0, binding = 1) uniform MlpChunk { vec4 v[MLP_CHUNK_VEC4S]; } mlp_chunk[MLP_CHUNKS];
layout(set = 0, binding = 2) readonly buffer Means { float means[]; };
layout(set = 0, binding = 3) readonly buffer Quats { vec4 quats[]; };
layout(set = 0, binding = 4) readonly buffer LogScales { vec2 log_scales[]; };
layout(set = 0, binding = 5) readonly buffer OpacityLogits { float opacity_logits[]; };
layout(set = 0, binding = 6) writeonly buffer OutMeans { float out_means[]; };
layout(set = 0, binding = 7) writeonly buffer OutQuats { vec4 out_quats[]; };
layout(set = 0, binding = 8) writeonly buffer OutLogScales { vec2 out_log_scales[]; };
layout(set = 0, binding = 9) writeonly buffer OutOpacityLogits { float out_opacity_logits[]; };
layout(set = 0, binding = 10) writeonly buffer Activations { vec4 activations[]; };

// Per-surfel vectors, four elements per vec4: llvmpipe keeps a private array
// in per-lane memory, so each vec4 access is one gather instead of four.
vec4 feat[MAX_WIDTH / 4u];
vec4 h0[MAX_WIDTH / 4u];

// Head h's second layer over hidden units k..k+3 (activations a2).
vec4 head_output(uint w2, uint w, uint h, uint k, vec4 a2) {
    vec4 acc = vec4(dot(MLP4(w2 + k), a2), 0.0, 0.0, 0.0);
    if (HEAD_OUT[h] > 1u) acc.y = dot(MLP4(w2 + w + k), a2);
    if (HEAD_OUT[h] > 2u) acc.z = dot(MLP4(w2 + 2u * w + k), a2);
    if (HEAD_OUT[h] > 3u) acc.w = dot(MLP4(w2 + 3u * w + k), a2);
    return acc;
}

void main() {
    uint n = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (n >= pc.count) return;
    vec3 mean = vec3(means[3u * n], means[3u * n + 1u], means[3u * n + 2u]);
    vec4 g = field_coords(mean);
    uint c = pc.channels, w = pc.width, f = feature_width();
    bool store = pc.store_activations != 0u;
    for (uint k = 0u; k < f; k += 4u) feat[k / 4u] = vec4(1.0);
    for (uint level = 0u; level < pc.levels; ++level) {
        for (uint p = 0u; p < 6u; ++p) {
            Sample s = plane_sample(level, p, g);
            for (uint k = 0u; k < c; k += 4u) {
                vec4 v = INTERPOLATE4(s, k);
                feat[(level * c + k) / 4u] *= v;
            }
        }
    }
    if (store) for (uint k = 0u; k < f; k += 4u) activations[act_at(k / 4u, n)] = feat[k / 4u];
    // Each layer computes two blocks of four outputs per pass, so that every
    // load of an input vector (a private-array gather on llvmpipe) serves
    // eight outputs; where the width is not a multiple of 8 the last pass
    // computes its one block twice (the same sums, stored twice, added once).
    for (uint o = 0u; o < w; o += 8u) {
        uint o1 = min(o + 4u, w - 4u);
        vec4 z0 = MLP4(trunk_b() + o), z1 = MLP4(trunk_b() + o1);
        for (uint k = 0u; k < f; k += 4u) {
            vec4 x = feat[k / 4u];
            z0 += vec4(dot(MLP4(o * f + k), x), dot(MLP4((o + 1u) * f + k), x),
                       dot(MLP4((o + 2u) * f + k), x), dot(MLP4((o + 3u) * f + k), x));
            z1 += vec4(dot(MLP4(o1 * f + k), x), dot(MLP4((o1 + 1u) * f + k), x),
                       dot(MLP4((o1 + 2u) * f + k), x), dot(MLP4((o1 + 3u) * f + k), x));
        }
        z0 = max(z0, 0.0);  // only relu(h0) is used
        z1 = max(z1, 0.0);
        h0[o / 4u] = z0;
        h0[o1 / 4u] = z1;
        if (store) {
            activations[act_at(act_a1() + o / 4u, n)] = z0;
            activations[act_at(act_a1() + o1 / 4u, n)] = z1;
        }
    }
    vec4 out_head[4];
    for (uint h = 0u; h < 4u; ++h) {
        uint w1 = head_w1(h), b1 = head_b1(h), w2 = head_w2(h), b2 = head_b2(h);
        vec4 acc = vec4(0.0);
        for (uint j = 0u; j < HEAD_OUT[h]; ++j) acc[j] = MLP1(b2 + j);
        for (uint k = 0u; k < w; k += 8u) {
            uint k1 = min(k + 4u, w - 4u);
            vec4 z0 = MLP4(b1 + k), z1 = MLP4(b1 + k1);
            for (uint i = 0u; i < w; i += 4u) {
                vec4 x = h0[i / 4u];
                z0 += vec4(dot(MLP4(w1 + k * w + i), x), dot(MLP4(w1 + (k + 1u) * w + i), x),
                           dot(MLP4(w1 + (k + 2u) * w + i), x), dot(MLP4(w1 + (k + 3u) * w + i), x));
                z1 += vec4(dot(MLP4(w1 + k1 * w + i), x), dot(MLP4(w1 + (k1 + 1u) * w + i), x),
                           dot(MLP4(w1 + (k1 + 2u) * w + i), x), dot(MLP4(w1 + (k1 + 3u) * w + i), x));
            }
            if (store) {
                activations[act_at(act_z1(h) + k / 4u, n)] = z0;
                activations[act_at(act_z1(h) + k1 / 4u, n)] = z1;
            }
            acc += head_output(w2, w, h, k, max(z0, 0.0));
            if (k1 != k) acc += head_output(w2, w, h, k1, max(z1, 0.0));
        }
        out_head[h] = acc;
    }
    for (uint k = 0u; k < 3u; ++k) out_means[3u * n + k] = mean[k] + out_head[0][k];
    out_quats[n] = quats[n] + out_head[1];
    out_log_scales[n] = log_scales[n] + out_head[2].xy;
    out_opacity_logits[n] = apply_opacity(opacity_logits[n], out_head[3].x).x;
    if (store) activations[act_at(act_theta(), n)] = vec4(out_head[3].x, 0.0, 0.0, 0.0);
}
