#version 450
// One invocation per SPI surfels (a specialization constant, as in
// forward.comp, where the multiply-add loops share each weight load between
// an invocation's surfels), S = workgroup-size surfels staged at a time, one
// pass (the host checks it stays within lavapipe's budget of 65535 loop
// iterations per invocation: src/deform/field.rs, backward_loop_iterations).
// Back-propagates dL/d(deformed mean, quaternion, log-scales, logit) through
// the opacity mode, the heads, the trunk, the plane products and the
// bilinear samples, reading the activations the forward kept (act_at,
// field.glsl) rather than recomputing them. Canonical gradients are ADDED per
// surfel (no contention).
// Plane gradients go straight to float atomics (texels rarely collide). MLP
// weight gradients are outer products summed over surfels: each layer stages
// every surfel's (output delta, input activation) in shared memory, the
// workgroup sums over its S surfels and issues one atomic per weight, S times
// fewer than per surfel. The host picks S so S x (outs + ins) fits STAGE.
// Weights are read four at a time from uniform blocks (MLP4, field.glsl);
// every invocation runs the MLP loops, live or not, to reach the barriers.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_EXT_shader_atomic_float : require
#include "common.glsl"
#include "field.glsl"
#include "surfel_buffers.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;

// N = surfels (pc.count). The field's planes and MLP, read, laid out as in forward.comp.
layout(set = 0, binding = 0) readonly buffer Planes { vec4 planes4[]; };  // [plane floats / 4]
// the flat MLP array as MLP_CHUNKS consecutive 64 KiB uniform blocks
layout(set = 0, binding = 1) uniform MlpChunk { vec4 v[MLP_CHUNK_VEC4S]; } mlp_chunk[MLP_CHUNKS];
layout(set = 0, binding = 2) readonly buffer Means { float means[]; };  // [N, 3] canonical, world space
layout(set = 0, binding = 3) readonly buffer OpacityLogits { float opacity_logits[]; };  // [N] canonical
// Bindings 4..7: dL/d(deformed geometry), read; 8..11: dL/d(canonical geometry), +=
// (shapes in surfel_buffers.glsl).
SURFEL_GEOMETRY_OF(4, readonly, VOut, v_out_)
SURFEL_GEOMETRY_OF(8, , V, v_)
layout(set = 0, binding = 12) buffer VPlanes { float v_planes[]; };  // [plane floats] dL/dplanes, += atomics
layout(set = 0, binding = 13) buffer VMlp { float v_mlp[]; };        // [MLP floats] dL/dMLP, += atomics
// [slots, N] vec4, slot-major: the forward's activations at the same parameters and time (act_at)
layout(set = 0, binding = 14) readonly buffer Activations { vec4 activations[]; };
WORK_COUNTERS(15)

const uint STAGE = 8192u;
shared vec4 stage[STAGE / 4u];

// Each invocation back-propagates SPI surfels (workgroup-size apart), so
// every weight it loads serves SPI multiply-adds (glsl/deform/forward.comp).
layout(constant_id = 1) const uint SPI = 1u;

// Per-surfel vectors, four elements per vec4 (one vector access on
// llvmpipe, which keeps private arrays in per-lane memory).
vec4 feat[SPI][MAX_WIDTH / 4u];
vec4 a1[SPI][MAX_WIDTH / 4u];  // relu(h0)
vec4 z1[SPI][MAX_WIDTH / 4u];  // a head's pre-activations, then dL/dz1
vec4 v_h0[SPI][MAX_WIDTH / 4u];

// A layer's staged (deltas, activations) of this invocation's surfel: deltas
// padded to 4, then the activations (ins is a multiple of 4), so blocks load
// as vec4s.
uint stage_at(uint outs, uint ins) {
    return gl_LocalInvocationID.x * (((outs + 3u) & ~3u) + ins);
}
#define STAGE_SET(at, v) stage[(at) >> 2u][(at) & 3u] = (v)
#define STAGE_SET4(at, v) stage[(at) >> 2u] = (v)

// Sums the staged outer products over the workgroup's surfels into v_mlp.
// Each invocation owns a 4x4 block of weights: two vector loads per surfel
// for 16 products (shared loads are the cost on lavapipe).
void accumulate(uint w_at, uint b_at, uint outs, uint ins) {
    barrier();
    uint groups = gl_WorkGroupSize.x, lid = gl_LocalInvocationID.x;
    uint out_blocks = (outs + 3u) / 4u, in_blocks = ins / 4u, stride = out_blocks + in_blocks;
    for (uint e = lid; e < out_blocks * in_blocks; e += groups) {
        uint ob = e / in_blocks, ib = e - ob * in_blocks;
        mat4 sum = mat4(0.0);  // sum[r][c]: output 4 ob + r, input 4 ib + c
        for (uint s = 0u; s < groups; s += 4u) {  // groups is a multiple of 4 (>= 32)
            uint at = s * stride;
            sum += outerProduct(stage[at + out_blocks + ib], stage[at + ob]);
            at += stride;
            sum += outerProduct(stage[at + out_blocks + ib], stage[at + ob]);
            at += stride;
            sum += outerProduct(stage[at + out_blocks + ib], stage[at + ob]);
            at += stride;
            sum += outerProduct(stage[at + out_blocks + ib], stage[at + ob]);
        }
        for (uint r = 0u; r < 4u && 4u * ob + r < outs; ++r) {
            uint at = w_at + (4u * ob + r) * ins + 4u * ib;
            for (uint c = 0u; c < 4u; ++c) if (sum[r][c] != 0.0) atomicAdd(v_mlp[at + c], sum[r][c]);
        }
    }
    for (uint ob = lid; ob < out_blocks; ob += groups) {
        vec4 sum = vec4(0.0);
        for (uint s = 0u; s < groups; s += 4u)
            sum += stage[s * stride + ob] + stage[(s + 1u) * stride + ob] + stage[(s + 2u) * stride + ob] +
                   stage[(s + 3u) * stride + ob];
        for (uint r = 0u; r < 4u && 4u * ob + r < outs; ++r)
            if (sum[r] != 0.0) atomicAdd(v_mlp[b_at + 4u * ob + r], sum[r]);
    }
    barrier();
}

// Weight gradients of head h's output layer (d = dL/d outputs, a = relu(z1))
// and hidden layer (d = dL/dz1, a = relu(h0)) for surfel m of every
// invocation; z1[m] holds what each needs.
void accumulate_head_output(uint h, uint m, vec4 d_out, bool live) {
    uint outs = HEAD_OUT[h], w = pc.width, at = stage_at(outs, w);
    for (uint j = 0u; j < outs; ++j) STAGE_SET(at + j, d_out[j]);
    for (uint k = 0u; k < w; k += 4u) STAGE_SET4(at + 4u + k, live ? max(z1[m][k / 4u], 0.0) : vec4(0.0));
    accumulate(head_w2(h), head_b2(h), outs, w);
}
void accumulate_head_hidden(uint h, uint m) {
    uint w = pc.width, at = stage_at(w, w);
    for (uint k = 0u; k < w; k += 4u) {
        STAGE_SET4(at + k, z1[m][k / 4u]);
        STAGE_SET4(at + w + k, a1[m][k / 4u]);
    }
    accumulate(head_w1(h), head_b1(h), w, w);
}

// dL/d(head outputs), and dL/do of the opacity mode in d_o.
vec4 head_delta(uint h, uint n, bool live, float theta, out float d_o) {
    d_o = 0.0;
    if (!live) return vec4(0.0);
    if (h == 0u) return vec4(v_out_means[3u * n], v_out_means[3u * n + 1u], v_out_means[3u * n + 2u], 0.0);
    if (h == 1u) return v_out_quats[n];
    if (h == 2u) return vec4(v_out_log_scales[n], 0.0, 0.0);
    vec3 op = apply_opacity(opacity_logits[n], theta);
    d_o = op.y;
    return vec4(v_out_opacity_logits[n] * op.z, 0.0, 0.0, 0.0);
}

// Planes and coordinates of surfel n (its dL/dfeatures in z1[m]): product
// rule over each level's six samples, four channels at a time. Returns
// dL/d(normalised coordinates).
vec4 planes_backward(uint m, vec4 g) {
    uint c = pc.channels;
    vec4 v_coord = vec4(0.0);
    for (uint level = 0u; level < pc.levels; ++level) {
        Sample s[6];
        for (uint p = 0u; p < 6u; ++p) s[p] = plane_sample(level, p, g);
        for (uint k = 0u; k < c; k += 4u) {
            vec4 v_f = z1[m][(level * c + k) / 4u];
            if (v_f == vec4(0.0)) continue;
            vec4 corners[24];  // [4 p + j]: corner j of sample p
            vec4 val[6];
            for (uint p = 0u; p < 6u; ++p) {
                val[p] = vec4(0.0);
                for (uint j = 0u; j < 4u; ++j) {
                    corners[4u * p + j] = PLANE4(s[p].corner[j] + k);
                    val[p] += s[p].weight[j] * corners[4u * p + j];
                }
            }
            for (uint p = 0u; p < 6u; ++p) {
                vec4 others = vec4(1.0);
                for (uint q = 0u; q < 6u; ++q) if (q != p) others *= val[q];
                vec4 v_val = v_f * others;
                vec4 along_a = vec4(0.0), along_b = vec4(0.0);
                for (uint j = 0u; j < 4u; ++j) {
                    vec4 v_t = v_val * s[p].weight[j];
                    uint at = s[p].corner[j] + k;
                    atomicAdd(v_planes[at], v_t.x);
                    atomicAdd(v_planes[at + 1u], v_t.y);
                    atomicAdd(v_planes[at + 2u], v_t.z);
                    atomicAdd(v_planes[at + 3u], v_t.w);
                    along_a += s[p].dweight_a[j] * corners[4u * p + j];
                    along_b += s[p].dweight_b[j] * corners[4u * p + j];
                }
                uvec2 ax = plane_axes(p);
                v_coord[ax.x] += dot(v_val, along_a);
                v_coord[ax.y] += dot(v_val, along_b);
            }
        }
    }
    return v_coord;
}

void main() {
    uint base = linear_workgroup() * gl_WorkGroupSize.x * SPI + gl_LocalInvocationID.x;
    uint n[SPI];
    bool live[SPI];
    for (uint m = 0u; m < SPI; ++m) {
        n[m] = base + m * gl_WorkGroupSize.x;
        live[m] = n[m] < pc.count;
    }
    uint w = pc.width, f = feature_width();
    // The forward's features and relu(trunk) (zeros when not live).
    [[dont_unroll]] for (uint m = 0u; m < SPI; ++m) {
        for (uint k = 0u; k < f; k += 4u) feat[m][k / 4u] = live[m] ? activations[act_at(k / 4u, n[m])] : vec4(0.0);
        for (uint o = 0u; o < w; o += 4u) {
            a1[m][o / 4u] = live[m] ? activations[act_at(act_a1() + o / 4u, n[m])] : vec4(0.0);
            v_h0[m][o / 4u] = vec4(0.0);
        }
    }
    // dL/dh0 from all heads (summing their weight gradients on the way), then
    // the trunk, planes and canonical gradients.
    float d_o[SPI];
    [[dont_unroll]] for (uint h = 0u; h < 4u; ++h) {
        uint w1 = head_w1(h), w2 = head_w2(h);
        vec4 d_out[SPI];
        [[dont_unroll]] for (uint m = 0u; m < SPI; ++m) {
            for (uint k = 0u; k < w; k += 4u) z1[m][k / 4u] = live[m] ? activations[act_at(act_z1(h) + k / 4u, n[m])] : vec4(0.0);
            float theta = h == 3u && live[m] ? activations[act_at(act_theta(), n[m])].x : 0.0;
            float d_o_h;
            d_out[m] = head_delta(h, n[m], live[m], theta, d_o_h);
            if (h == 3u) d_o[m] = d_o_h;
            accumulate_head_output(h, m, d_out[m], live[m]);
        }
        // z1 becomes dL/dz1 from the head's output deltas.
        for (uint k = 0u; k < w; k += 4u) {
            vec4 r0 = MLP4(w2 + k);
            vec4 r1 = HEAD_OUT[h] > 1u ? MLP4(w2 + w + k) : vec4(0.0);
            vec4 r2 = HEAD_OUT[h] > 2u ? MLP4(w2 + 2u * w + k) : vec4(0.0);
            vec4 r3 = HEAD_OUT[h] > 3u ? MLP4(w2 + 3u * w + k) : vec4(0.0);
            for (uint m = 0u; m < SPI; ++m) {
                vec4 va = r0 * d_out[m].x;
                if (HEAD_OUT[h] > 1u) va += r1 * d_out[m].y;
                if (HEAD_OUT[h] > 2u) va += r2 * d_out[m].z;
                if (HEAD_OUT[h] > 3u) va += r3 * d_out[m].w;
                z1[m][k / 4u] = mix(vec4(0.0), va, greaterThan(z1[m][k / 4u], vec4(0.0)));
            }
        }
        [[dont_unroll]] for (uint m = 0u; m < SPI; ++m) accumulate_head_hidden(h, m);
        // v_h0 += W1^T dL/dz1 over four rows at a time, two blocks of four
        // inputs per pass so that each load of dL/dz1 serves eight; where
        // the width is not a multiple of 8 the last pass computes its one
        // block twice (the same sums from the same start, stored twice).
        for (uint i = 0u; i < w; i += 8u) {
            uint i1 = min(i + 4u, w - 4u);
            vec4 v0[SPI], v1[SPI];
            for (uint m = 0u; m < SPI; ++m) {
                v0[m] = v_h0[m][i / 4u];
                v1[m] = v_h0[m][i1 / 4u];
            }
            for (uint k = 0u; k < w; k += 4u) {
                for (uint m = 0u; m < SPI; ++m) {
                    vec4 vz = z1[m][k / 4u];
                    v0[m] += LAYER4_T(w1, w, k, i, vz);
                    v1[m] += LAYER4_T(w1, w, k, i1, vz);
                }
            }
            for (uint m = 0u; m < SPI; ++m) {
                v_h0[m][i / 4u] = v0[m];
                v_h0[m][i1 / 4u] = v1[m];
            }
        }
    }
    [[dont_unroll]] for (uint m = 0u; m < SPI; ++m) {
        for (uint i = 0u; i < w; i += 4u) v_h0[m][i / 4u] = mix(vec4(0.0), v_h0[m][i / 4u], greaterThan(a1[m][i / 4u], vec4(0.0)));
        uint at = stage_at(w, f);  // trunk: d = dL/dh0, a = features
        for (uint o = 0u; o < w; o += 4u) STAGE_SET4(at + o, v_h0[m][o / 4u]);
        for (uint k = 0u; k < f; k += 4u) STAGE_SET4(at + w + k, feat[m][k / 4u]);
        accumulate(0u, trunk_b(), w, f);
    }
    for (uint k = 0u; k < f; k += 8u) {  // z1 = dL/dfeat = trunk^T dL/dh0, as above
        uint k1 = min(k + 4u, f - 4u);
        vec4 v0[SPI], v1[SPI];
        for (uint m = 0u; m < SPI; ++m) {
            v0[m] = vec4(0.0);
            v1[m] = vec4(0.0);
        }
        for (uint o = 0u; o < w; o += 4u) {
            for (uint m = 0u; m < SPI; ++m) {
                vec4 vh = v_h0[m][o / 4u];
                v0[m] += LAYER4_T(0u, f, o, k, vh);
                v1[m] += LAYER4_T(0u, f, o, k1, vh);
            }
        }
        for (uint m = 0u; m < SPI; ++m) {
            z1[m][k / 4u] = v0[m];
            z1[m][k1 / 4u] = v1[m];
        }
    }
    [[dont_unroll]] for (uint m = 0u; m < SPI; ++m) {
        if (!live[m]) continue;
        uint i = n[m];
        vec3 mean = vec3(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
        vec4 v_coord = planes_backward(m, field_coords(mean));
        vec3 v_mean = v_coord.xyz * 2.0 / (pc.aabb_max.xyz - pc.aabb_min.xyz);
        v_mean += vec3(v_out_means[3u * i], v_out_means[3u * i + 1u], v_out_means[3u * i + 2u]);
        for (uint k = 0u; k < 3u; ++k) v_means[3u * i + k] += v_mean[k];
        v_quats[i] += v_out_quats[i];
        v_log_scales[i] += v_out_log_scales[i];
        v_opacity_logits[i] += v_out_opacity_logits[i] * d_o[m];
    }
    // Per live surfel: the MLP twice (input and weight gradients) and the
    // planes three times (values again, then corner and coordinate
    // gradients); reads the activations, the output gradients and the plane
    // corners, adds into the canonical gradients (read and written) and into
    // the plane gradients' corners (atomics: read and written).
    uint lives = 0u;
    for (uint m = 0u; m < SPI; ++m) lives += live[m] ? 1u : 0u;
    count_work(lives * (2u * field_mlp_flops() + 3u * field_planes_flops()),
               lives * (field_activation_bytes() + 3u * FIELD_GEOMETRY_BYTES + 3u * field_planes_bytes()));
}
