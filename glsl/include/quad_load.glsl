// Loads shared by a subgroup's first four lanes. lavapipe (Mesa 22.3) runs
// every storage-buffer and shared-memory load one lane at a time, even at a
// uniform address, so a value all lanes need costs a loop over the subgroup.
// Letting lanes 0..3 fetch four different values in one load and
// broadcasting them turns four such loops into one; on GPUs the broadcasts
// are cheap register moves. Every subgroup has at least 4 lanes (a device
// requirement) and lanes 0..3 must be active: call in uniform control flow.
#ifndef QUAD_LOAD_GLSL
#define QUAD_LOAD_GLSL
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require

// Which of four consecutive values this lane fetches.
uint quad_lane() { return gl_SubgroupInvocationID & 3u; }

// The four values lanes 0..3 fetched, as one vector.
vec4 quad_gather(float v) {
    return vec4(subgroupBroadcast(v, 0u), subgroupBroadcast(v, 1u), subgroupBroadcast(v, 2u), subgroupBroadcast(v, 3u));
}

#endif
