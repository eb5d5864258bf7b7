// Layout shared by the radix-sort kernels and prims::sort.
#ifndef RADIX_GLSL
#define RADIX_GLSL
#define RADIX_BITS 8u
#define RADIX 256u
// Largest workgroup of the sort kernels (prims::sort checks it): the digit
// counters, RADIX x (workgroup + 1) u32, must fit in 32 KiB of shared memory.
#define RADIX_MAX_WORKGROUP 16u
// meta: [0..3) grid of the per-block passes, [3] histogram length, [4] element count:
// the dispatch-args record (ARGS_* in common.glsl, which the sort kernels include first).
#define META_COUNT ARGS_COUNT

// Invocation i of a workgroup owns the ITEMS consecutive elements from
// block * WG * ITEMS + i * ITEMS, so (invocation, item) order is index order.
// Its digit counters are column i of `digit_counts` (nothing else writes it,
// so no atomics); the row stride WG + 1 keeps a digit's row off one bank.
shared uint digit_counts[RADIX * (RADIX_MAX_WORKGROUP + 1u)];

uint counter_at(uint digit, uint invocation) {
    return digit * (gl_WorkGroupSize.x + 1u) + invocation;
}

// Where invocation i's count of `digit` in `block` sits in the per-invocation
// counts the histogram pass hands the scatter: [blocks, RADIX, WG].
uint invocation_count_at(uint block, uint digit, uint invocation) {
    return (block * RADIX + digit) * gl_WorkGroupSize.x + invocation;
}
#endif
