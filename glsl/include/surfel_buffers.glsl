// The storage blocks of a surfel set's geometry (src/splat/raster.rs
// `SurfelSet`: means, quats, log_scales, opacity_logits) at bindings
// FIRST..FIRST+3, as the raster and field kernels take them; ACCESS is
// readonly, writeonly or empty (read-write).
// SURFEL_GEOMETRY declares blocks Means .. OpacityLogits holding means ..
// opacity_logits; SURFEL_GEOMETRY_OF(FIRST, ACCESS, Out, out_) declares
// OutMeans .. holding out_means .. (glslang pastes onto a named prefix only).
// N = surfels (the set's count; buffers may be larger). Per binding:
//   FIRST      Means          float [N, 3] interleaved xyz, world space
//   FIRST + 1  Quats          vec4  [N] rotation (w, x, y, z), not normalised
//   FIRST + 2  LogScales      vec2  [N] log of the tangent-plane scales (s_u, s_v), world units
//   FIRST + 3  OpacityLogits  float [N] opacity before the sigmoid
// The same shapes hold for gradient sets (dL/d of each array; kernels ADD into
// read-write ones).
#ifndef SURFEL_BUFFERS_GLSL
#define SURFEL_BUFFERS_GLSL

#define SURFEL_GEOMETRY(FIRST, ACCESS) \
    layout(set = 0, binding = FIRST) ACCESS buffer Means { float means[]; }; \
    layout(set = 0, binding = FIRST + 1) ACCESS buffer Quats { vec4 quats[]; }; \
    layout(set = 0, binding = FIRST + 2) ACCESS buffer LogScales { vec2 log_scales[]; }; \
    layout(set = 0, binding = FIRST + 3) ACCESS buffer OpacityLogits { float opacity_logits[]; };

#define SURFEL_GEOMETRY_OF(FIRST, ACCESS, BLOCK, VAR) \
    layout(set = 0, binding = FIRST) ACCESS buffer BLOCK##Means { float VAR##means[]; }; \
    layout(set = 0, binding = FIRST + 1) ACCESS buffer BLOCK##Quats { vec4 VAR##quats[]; }; \
    layout(set = 0, binding = FIRST + 2) ACCESS buffer BLOCK##LogScales { vec2 VAR##log_scales[]; }; \
    layout(set = 0, binding = FIRST + 3) ACCESS buffer BLOCK##OpacityLogits { float VAR##opacity_logits[]; };

#endif
