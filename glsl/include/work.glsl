// Work counters (gpu::Recorder, printed by `st2dgs-vk profile` beside each
// pass's time). A kernel that tallies its work declares WORK_COUNTERS(n) as
// its last binding n (the recorder binds it, not the caller) and calls
// count_work(flops, bytes) with what its invocation did: floating-point
// operations (add, multiply, compare-select, divide, exp, sqrt: 1 each; an
// FMA: 2) and bytes of buffer loads and stores (not shared memory, not the
// uniform-block weights every invocation rereads). Integer index arithmetic
// is not counted. Slot: [0] WORK_OFF when the frame is not counting, then
// FLOPs and bytes as u64 (lo, hi). Subgroup sums first, so a subgroup adds
// once; it works in divergent code (sums over the active invocations).
#ifndef WORK_GLSL
#define WORK_GLSL
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#define WORK_COUNTERS(BINDING)                                                   \
    layout(set = 0, binding = BINDING) buffer Work { uint work[]; };             \
    void add_wide_(uint at, uint x) {                                            \
        uint old = atomicAdd(work[at], x);                                       \
        if (old + x < old) atomicAdd(work[at + 1u], 1u);                         \
    }                                                                            \
    void count_work(uint flops, uint bytes) {                                    \
        if (work[0] == 0xffffffffu) return;                                      \
        uint f = subgroupAdd(flops), b = subgroupAdd(bytes);                     \
        if (subgroupElect()) {                                                   \
            add_wide_(1u, f);                                                    \
            add_wide_(3u, b);                                                    \
        }                                                                        \
    }                                                                            \
    /* For kernels of one uniform job per invocation: invocation 0 of each */   \
    /* workgroup counts `live` jobs at once (fewer atomics than each). */       \
    void count_group_work(uint live, uint flops_each, uint bytes_each) {         \
        if (gl_LocalInvocationID.x == 0u) count_work(live * flops_each, live * bytes_each); \
    }
#endif
