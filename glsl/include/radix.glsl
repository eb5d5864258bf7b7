// Layout shared by the radix-sort kernels and prims::sort.
#ifndef RADIX_GLSL
#define RADIX_GLSL
#define RADIX_BITS 4u
#define RADIX 16u
// Largest workgroup of the sort kernels (prims::sort checks it).
#define RADIX_MAX_WORKGROUP 256u
// meta: [0..3) grid of the per-block passes, [3] histogram length, [4] element count:
// the dispatch-args record (ARGS_* in common.glsl, which the sort kernels include first).
#define META_COUNT ARGS_COUNT
#endif
