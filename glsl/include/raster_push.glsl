// Push constants of the per-tile raster kernels, mirrored by splat::RasterPush.
layout(push_constant) uniform Push {
    uint width;
    uint height;
    uint tiles_x;
    uint tiles_y;
    vec4 background;  // RGB composited under the remaining transmittance; w unused
} pc;

// One workgroup per 16x16 tile; each invocation holds PIXELS pixels of a
// tile column, (x, y + q TILE / PIXELS) for q < PIXELS, picked by the host
// per device (a power of two <= TILE; src/splat/raster.rs).
layout(constant_id = 1) const uint PIXELS = 1u;
const uint BATCH = TILE * TILE / PIXELS;  // records staged at a time: one per invocation
// Loops over an invocation's pixels run to TILE and skip q >= PIXELS: a
// constant trip count unrolls at build time, so no driver runs them as loops
// (lavapipe's loop budget counts every iteration).
#define FOR_PIXEL(q) [[unroll]] for (uint q = 0u; q < TILE; ++q) if (q < PIXELS)

// The first (q = 0) pixel this invocation holds in its tile.
uvec2 tile_pixel(uint tile) {
    uvec2 origin = TILE * uvec2(tile % pc.tiles_x, tile / pc.tiles_x);
    return origin + uvec2(gl_LocalInvocationID.x % TILE, gl_LocalInvocationID.x / TILE);
}
