// Push constants of the per-tile raster kernels, mirrored by splat::RasterPush.
layout(push_constant) uniform Push {
    uint width;
    uint height;
    uint tiles_x;
    uint tiles_y;
    vec4 background;  // RGB composited under the remaining transmittance; w unused
} pc;

// The pixel this invocation owns in its 16x16 tile (one workgroup per tile).
uvec2 tile_pixel(uint tile) {
    uvec2 origin = TILE * uvec2(tile % pc.tiles_x, tile / pc.tiles_x);
    return origin + uvec2(gl_LocalInvocationID.x % TILE, gl_LocalInvocationID.x / TILE);
}
