#version 450
// One invocation per SPI surfels (a specialization constant: 1 on GPUs, 4 on
// CPU drivers; src/deform/field.rs). Per surfel: samples the six planes of every level at the
// canonical mean and time t, multiplies them per level into the feature
// vector, runs the MLP (trunk, then four ReLU heads) and writes the deformed
// mean, quaternion, log-scales and opacity logit; for training, also the
// activations the backward reads (act_at, field.glsl) instead of recomputing.
// Every invocation reads the same MLP weights, four at a time, from uniform
// blocks (MLP4, field.glsl), each load serving its SPI surfels. Loops over an
// invocation's surfels that hold no multiply-adds stay loops (dont_unroll):
// unrolled, the kernel took minutes to compile on lavapipe.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "field.glsl"
#include "surfel_buffers.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;

// N = surfels (pc.count). The field's parameters (layouts in field.glsl). Planes: [plane floats / 4]
// vec4, levels x 6 planes back to back, texel (i, j) channel c at the plane's offset + (j w + i) C + c
layout(set = 0, binding = 0) readonly buffer Planes { vec4 planes4[]; };
// the flat MLP array (FieldConfig::mlp_layout), bound as MLP_CHUNKS consecutive 64 KiB uniform blocks
layout(set = 0, binding = 1) uniform MlpChunk { vec4 v[MLP_CHUNK_VEC4S]; } mlp_chunk[MLP_CHUNKS];
// Bindings 2..5: canonical geometry (world space), read; 6..9: the deformed geometry, overwritten
// (shapes in surfel_buffers.glsl).
SURFEL_GEOMETRY(2, readonly)
SURFEL_GEOMETRY_OF(6, writeonly, Out, out_)
// [slots, N] vec4, slots = FieldConfig::activation_floats / 4, slot-major (act_at, field.glsl):
// what the backward reads; written only when store_activations = 1 (else a 4-float dummy)
layout(set = 0, binding = 10) writeonly buffer Activations { vec4 activations[]; };
WORK_COUNTERS(11)

// Each invocation deforms SPI surfels (workgroup-size apart), so every
// weight it loads (a broadcast on llvmpipe) serves SPI multiply-adds; the
// host picks SPI per device (src/deform/field.rs, surfels_per_invocation).
// Per-surfel vectors, four elements per vec4: llvmpipe keeps a private array
// in per-lane memory, so each vec4 access is one vector load instead of four.
layout(constant_id = 1) const uint SPI = 1u;
vec4 feat[SPI][MAX_WIDTH / 4u];
vec4 h0[SPI][MAX_WIDTH / 4u];

// Head h's second layer over hidden units k..k+3 (activations a2).
vec4 head_output(uint w2, uint w, uint h, uint k, vec4 a2) {
    vec4 acc = vec4(dot(MLP4(w2 + k), a2), 0.0, 0.0, 0.0);
    if (HEAD_OUT[h] > 1u) acc.y = dot(MLP4(w2 + w + k), a2);
    if (HEAD_OUT[h] > 2u) acc.z = dot(MLP4(w2 + 2u * w + k), a2);
    if (HEAD_OUT[h] > 3u) acc.w = dot(MLP4(w2 + 3u * w + k), a2);
    return acc;
}

void main() {
    uint base = linear_workgroup() * gl_WorkGroupSize.x * SPI + gl_LocalInvocationID.x;
    uint n[SPI];
    bool live[SPI];
    for (uint m = 0u; m < SPI; ++m) {
        n[m] = base + m * gl_WorkGroupSize.x;
        live[m] = n[m] < pc.count;
    }
    if (!live[0]) return;
    uint c = pc.channels, w = pc.width, f = feature_width();
    bool store = pc.store_activations != 0u;
    vec3 mean[SPI];
    [[dont_unroll]] for (uint m = 0u; m < SPI; ++m) {
        uint at = live[m] ? n[m] : n[0];
        mean[m] = vec3(means[3u * at], means[3u * at + 1u], means[3u * at + 2u]);
        vec4 g = field_coords(mean[m]);
        for (uint k = 0u; k < f; k += 4u) feat[m][k / 4u] = vec4(1.0);
        for (uint level = 0u; level < pc.levels; ++level) {
            for (uint p = 0u; p < 6u; ++p) {
                Sample s = plane_sample(level, p, g);
                for (uint k = 0u; k < c; k += 4u) feat[m][(level * c + k) / 4u] *= INTERPOLATE4(s, k);
            }
        }
        if (store && live[m]) for (uint k = 0u; k < f; k += 4u) activations[act_at(k / 4u, n[m])] = feat[m][k / 4u];
    }
    // Each layer computes two blocks of four outputs per pass, so that every
    // load of an input vector serves eight outputs; where the width is not a
    // multiple of 8 the last pass computes its one block twice (the same
    // sums, stored twice, added once).
    for (uint o = 0u; o < w; o += 8u) {
        uint o1 = min(o + 4u, w - 4u);
        vec4 z0[SPI], z1[SPI];
        for (uint m = 0u; m < SPI; ++m) {
            z0[m] = MLP4(trunk_b() + o);
            z1[m] = MLP4(trunk_b() + o1);
        }
        for (uint k = 0u; k < f; k += 4u) {
            for (uint m = 0u; m < SPI; ++m) {
                vec4 x = feat[m][k / 4u];
                z0[m] += LAYER4(0u, f, o, k, x);
                z1[m] += LAYER4(0u, f, o1, k, x);
            }
        }
        for (uint m = 0u; m < SPI; ++m) {
            h0[m][o / 4u] = max(z0[m], 0.0);  // only relu(h0) is used
            h0[m][o1 / 4u] = max(z1[m], 0.0);
            if (store && live[m]) {
                activations[act_at(act_a1() + o / 4u, n[m])] = h0[m][o / 4u];
                activations[act_at(act_a1() + o1 / 4u, n[m])] = h0[m][o1 / 4u];
            }
        }
    }
    vec4 out_head[SPI][4];
    [[dont_unroll]] for (uint h = 0u; h < 4u; ++h) {
        uint w1 = head_w1(h), b1 = head_b1(h), w2 = head_w2(h), b2 = head_b2(h);
        vec4 acc[SPI];
        for (uint m = 0u; m < SPI; ++m) {
            acc[m] = vec4(0.0);
            for (uint j = 0u; j < HEAD_OUT[h]; ++j) acc[m][j] = MLP1(b2 + j);
        }
        for (uint k = 0u; k < w; k += 8u) {
            uint k1 = min(k + 4u, w - 4u);
            vec4 z0[SPI], z1[SPI];
            for (uint m = 0u; m < SPI; ++m) {
                z0[m] = MLP4(b1 + k);
                z1[m] = MLP4(b1 + k1);
            }
            for (uint i = 0u; i < w; i += 4u) {
                for (uint m = 0u; m < SPI; ++m) {
                    vec4 x = h0[m][i / 4u];
                    z0[m] += LAYER4(w1, w, k, i, x);
                    z1[m] += LAYER4(w1, w, k1, i, x);
                }
            }
            for (uint m = 0u; m < SPI; ++m) {
                if (store && live[m]) {
                    activations[act_at(act_z1(h) + k / 4u, n[m])] = z0[m];
                    activations[act_at(act_z1(h) + k1 / 4u, n[m])] = z1[m];
                }
                acc[m] += head_output(w2, w, h, k, max(z0[m], 0.0));
                if (k1 != k) acc[m] += head_output(w2, w, h, k1, max(z1[m], 0.0));
            }
        }
        for (uint m = 0u; m < SPI; ++m) out_head[m][h] = acc[m];
    }
    [[dont_unroll]] for (uint m = 0u; m < SPI; ++m) {
        if (!live[m]) continue;
        uint i = n[m];
        for (uint k = 0u; k < 3u; ++k) out_means[3u * i + k] = mean[m][k] + out_head[m][0][k];
        out_quats[i] = quats[i] + out_head[m][1];
        out_log_scales[i] = log_scales[i] + out_head[m][2].xy;
        out_opacity_logits[i] = apply_opacity(opacity_logits[i], out_head[m][3].x).x;
        if (store) activations[act_at(act_theta(), i)] = vec4(out_head[m][3].x, 0.0, 0.0, 0.0);
    }
    // Per live surfel: planes, MLP, and the output sums and opacity (~20);
    // geometry read and written, plane corners, kept activations.
    uint lives = 0u;
    for (uint m = 0u; m < SPI; ++m) lives += live[m] ? 1u : 0u;
    count_work(lives * (field_planes_flops() + field_mlp_flops() + 20u),
               lives * (2u * FIELD_GEOMETRY_BYTES + field_planes_bytes() + (store ? field_activation_bytes() : 0u)));
}
