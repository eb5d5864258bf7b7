// The deformation field's layout and sampling (docs/method.md §3), mirrored by
// src/deform/mod.rs (FieldConfig::plane_layout, mlp_layout) and
// src/reference/deform.rs.
#ifndef FIELD_GLSL
#define FIELD_GLSL

const uint MAX_WIDTH = 128u;
const uint OPACITY_NONE = 0u;
const uint OPACITY_ADDITION = 1u;
const uint OPACITY_MULTIPLICATION = 2u;
const uint OPACITY_COMPOSITION = 3u;
const uint HEAD_OUT[4] = uint[4](3u, 4u, 2u, 1u);

layout(push_constant) uniform Push {
    vec4 aabb_min;      // xyz; w = the time t in [0, 1]
    vec4 aabb_max;      // xyz; w unused
    uvec4 spatial_res;  // texels along x, y, z per level (levels <= 4)
    uint time_res;      // texels along t
    uint channels;      // C per texel and level, a multiple of 4
    uint levels;
    uint width;         // MLP width W
    uint count;         // surfels N
    uint opacity_mode;
    uint store_activations;  // forward only: 1 = keep what the backward reads
} pc;

// The MLP weights, which every invocation reads at the same addresses, come
// from uniform blocks: 64 KiB chunks of the flat parameter array (the
// including kernel declares `MlpChunk { vec4 v[MLP_CHUNK_VEC4S]; }
// mlp_chunk[MLP_CHUNKS]`; the host binds the buffer's consecutive chunks).
// llvmpipe loads a uniform block without the per-lane loop a storage buffer
// load costs, and GPUs serve it from their constant caches. Mirrored by
// src/deform/mod.rs (MLP_CHUNKS).
const uint MLP_CHUNKS = 6u;
const uint MLP_CHUNK_VEC4S = 4096u;
// Weights a..a+3 (a a multiple of 4: every row and block of the layout starts
// on a vec4). Loops over weights advance 4 at a time, which also keeps them far
// from lavapipe's budget of 65535 loop iterations per invocation.
#define MLP4(a) mlp_chunk[(a) / (4u * MLP_CHUNK_VEC4S)].v[((a) / 4u) % MLP_CHUNK_VEC4S]
#define MLP1(a) MLP4((a) & ~3u)[(a) & 3u]

// A layer's weights from `at` in rows of `ins`: LAYER4 is the contribution of
// inputs k..k+3 (x) to outputs o..o+3; LAYER4_T, of rows o..o+3 (deltas d) to
// the transposed product's outputs k..k+3, as the backward needs.
#define LAYER4(at, ins, o, k, x) vec4(dot(MLP4((at) + (o) * (ins) + (k)), x), dot(MLP4((at) + ((o) + 1u) * (ins) + (k)), x), \
                                     dot(MLP4((at) + ((o) + 2u) * (ins) + (k)), x), dot(MLP4((at) + ((o) + 3u) * (ins) + (k)), x))
#define LAYER4_T(at, ins, o, k, d) (MLP4((at) + (o) * (ins) + (k)) * (d).x + MLP4((at) + ((o) + 1u) * (ins) + (k)) * (d).y + \
                                    MLP4((at) + ((o) + 2u) * (ins) + (k)) * (d).z + MLP4((at) + ((o) + 3u) * (ins) + (k)) * (d).w)

// Channels k..k+3 of a plane texel as one vector load (channels is a
// multiple of 4, so every texel starts on a vec4; the including kernel
// declares `planes4`). llvmpipe loads a vec4 in one pass over the lanes
// where four float loads take four.
#define PLANE4(at) planes4[(at) >> 2u]

// Channels k..k+3 of a bilinear sample.
#define INTERPOLATE4(s, k) \
    ((s).weight.x * PLANE4((s).corner.x + (k)) + (s).weight.y * PLANE4((s).corner.y + (k)) + \
     (s).weight.z * PLANE4((s).corner.z + (k)) + (s).weight.w * PLANE4((s).corner.w + (k)))

// Plane p's axes: (width axis, height axis), 3 = time.
uvec2 plane_axes(uint p) {
    const uvec2 axes[6] = uvec2[6](uvec2(0, 1), uvec2(0, 2), uvec2(0, 3), uvec2(1, 2), uvec2(1, 3), uvec2(2, 3));
    return axes[p];
}

uint axis_res(uint level, uint axis) {
    return axis == 3u ? pc.time_res : pc.spatial_res[level];
}

// (offset in floats, width, height) of plane p of a level.
uvec3 plane_layout(uint level, uint p) {
    uint offset = 0u;
    for (uint l = 0u; l < pc.levels; ++l) {
        for (uint q = 0u; q < 6u; ++q) {
            uvec2 ax = plane_axes(q);
            uint w = axis_res(l, ax.x), h = axis_res(l, ax.y);
            if (l == level && q == p) return uvec3(offset, w, h);
            offset += w * h * pc.channels;
        }
    }
    return uvec3(0u);
}

uint feature_width() { return pc.channels * pc.levels; }

// MLP offsets: trunk (W x F) + bias, then per head W1 (W x W), b1, W2 (out x W),
// b2 padded to 4 floats.
uint trunk_b() { return pc.width * feature_width(); }
uint head_w1(uint h) {
    uint w = pc.width;
    uint at = w * feature_width() + w;
    for (uint k = 0u; k < h; ++k) at += w * w + w + HEAD_OUT[k] * w + 4u;
    return at;
}
uint head_b1(uint h) { return head_w1(h) + pc.width * pc.width; }
uint head_w2(uint h) { return head_b1(h) + pc.width; }
uint head_b2(uint h) { return head_w2(h) + HEAD_OUT[h] * pc.width; }

// The activations the forward keeps for the backward (host:
// Field::activation_floats), as vec4 slots: the features, relu(trunk), head
// h's pre-activations, the opacity head's output. Slot k of surfel n lives at
// k x count + n, so neighbouring surfels' slots sit side by side.
uint act_at(uint slot, uint n) { return slot * pc.count + n; }
uint act_a1() { return feature_width() / 4u; }
uint act_z1(uint h) { return (feature_width() + (1u + h) * pc.width) / 4u; }
uint act_theta() { return (feature_width() + 5u * pc.width) / 4u; }

// Work per surfel of the field's kernels (work.glsl). Planes: per level
// and plane, the bilinear sample's weights (12) and per channel four
// weighted corners and the product into the feature (9); the corners'
// floats are what is read. MLP: a multiply-add (2) per weight, a bias
// and a ReLU (2) per output, for the trunk and the four heads.
uint field_planes_flops() { return pc.levels * 6u * (12u + 9u * pc.channels); }
uint field_planes_bytes() { return pc.levels * 6u * 16u * pc.channels; }
uint field_mlp_flops() {
    uint w = pc.width, flops = 2u * w * feature_width() + 2u * w;
    for (uint h = 0u; h < 4u; ++h) flops += 2u * w * w + 2u * w + 2u * HEAD_OUT[h] * w + HEAD_OUT[h];
    return flops;
}
// A surfel's geometry (mean, quaternion, log-scales, logit): 40 bytes.
const uint FIELD_GEOMETRY_BYTES = 40u;
uint field_activation_bytes() { return (act_theta() + 1u) * 16u; }

// Normalised coordinates: xyz by the box, t from [0, 1] to [-1, 1].
vec4 field_coords(vec3 mean) {
    vec3 xyz = 2.0 * (mean - pc.aabb_min.xyz) / (pc.aabb_max.xyz - pc.aabb_min.xyz) - 1.0;
    return vec4(xyz, 2.0 * pc.aabb_min.w - 1.0);
}

// Corner-aligned, border-clamped texel position: (i0, fraction, d(position)/d(coordinate)).
vec3 texel(float g, uint res) {
    float scale = 0.5 * float(res - 1u);
    float u = (g + 1.0) * scale;
    float du = scale;
    if (u <= 0.0) { u = 0.0; du = 0.0; }
    if (u >= float(res - 1u)) { u = float(res - 1u); du = 0.0; }
    float i0 = min(floor(u), float(res - 2u));
    return vec3(i0, u - i0, du);
}

// One bilinear sample of a plane: corner offsets (channel 0) and weights, and
// the weights' derivatives along the plane's two coordinates.
struct Sample {
    uvec4 corner;
    vec4 weight;
    vec4 dweight_a;
    vec4 dweight_b;
};

Sample plane_sample(uint level, uint p, vec4 g) {
    uvec3 lay = plane_layout(level, p);
    uvec2 ax = plane_axes(p);
    vec3 ta = texel(g[ax.x], lay.y);
    vec3 tb = texel(g[ax.y], lay.z);
    uint ia = uint(ta.x), ib = uint(tb.x);
    float fa = ta.y, fb = tb.y;
    Sample s;
    uint c = pc.channels;
    s.corner = lay.x + c * uvec4(ib * lay.y + ia, ib * lay.y + ia + 1u, (ib + 1u) * lay.y + ia, (ib + 1u) * lay.y + ia + 1u);
    s.weight = vec4((1.0 - fa) * (1.0 - fb), fa * (1.0 - fb), (1.0 - fa) * fb, fa * fb);
    s.dweight_a = ta.z * vec4(-(1.0 - fb), 1.0 - fb, -fb, fb);
    s.dweight_b = tb.z * vec4(-(1.0 - fa), -fa, 1.0 - fa, fa);
    return s;
}

float sigmoid(float x) { return 1.0 / (1.0 + exp(-x)); }

// Deformed logit and its derivatives with respect to o and Θ.
vec3 apply_opacity(float o, float theta) {
    if (pc.opacity_mode == OPACITY_ADDITION) return vec3(o + theta, 1.0, 1.0);
    if (pc.opacity_mode == OPACITY_COMPOSITION) {
        float s = sigmoid(theta);
        return vec3(o * s, s, o * s * (1.0 - s));
    }
    if (pc.opacity_mode == OPACITY_MULTIPLICATION) {
        float so = sigmoid(o), st = sigmoid(theta);
        float p = so * st;
        return vec3(log(p) - log(1.0 - p), (1.0 - so) / (1.0 - p), (1.0 - st) / (1.0 - p));
    }
    return vec3(o, 1.0, 0.0);
}

#endif
