// Workgroup-wide sums built from subgroup arithmetic; correct for any subgroup
// size that divides the workgroup size (4..64 tested).
#ifndef SUBGROUP_SCAN_GLSL
#define SUBGROUP_SCAN_GLSL
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require

// One slot per subgroup (at most 1024 invocations / subgroups of 4) plus the
// total. Fixed-size: spirv-reflect 0.2 rejects spec-constant-sized arrays.
shared uint wg_subgroup_sums[257];

// Exclusive prefix of `value` over the workgroup in invocation order; `total`
// receives the workgroup sum. Contains two barriers: call in uniform control flow.
uint workgroup_exclusive_add(uint value, out uint total) {
    uint in_subgroup = subgroupExclusiveAdd(value);
    uint subgroup_sum = subgroupAdd(value);
    if (subgroupElect()) wg_subgroup_sums[gl_SubgroupID] = subgroup_sum;
    barrier();
    if (gl_SubgroupID == 0u) {
        // The first subgroup scans the per-subgroup sums in chunks of its own width.
        uint carry = 0u;
        for (uint base = 0u; base < gl_NumSubgroups; base += gl_SubgroupSize) {
            uint i = base + gl_SubgroupInvocationID;
            uint x = i < gl_NumSubgroups ? wg_subgroup_sums[i] : 0u;
            uint ex = subgroupExclusiveAdd(x);
            if (i < gl_NumSubgroups) wg_subgroup_sums[i] = ex + carry;
            carry += subgroupAdd(x);
        }
        if (subgroupElect()) wg_subgroup_sums[gl_NumSubgroups] = carry;
    }
    barrier();
    total = wg_subgroup_sums[gl_NumSubgroups];
    return wg_subgroup_sums[gl_SubgroupID] + in_subgroup;
}

#endif
