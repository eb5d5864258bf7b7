// Push constants of the per-surfel raster passes (preprocess and its
// backward), mirrored by splat::PreprocessPush.
layout(push_constant) uniform Push {
    mat4 world_to_camera;
    vec4 intrinsics;  // fx, fy, cx, cy with the principal point shifted by -0.5
    uint count;      // surfels N
    uint sh_degree;  // active SH degree, 0..3
    uint color_stride;  // 48: SH coefficients; 3: RGB used as is
    uint width;
    uint height;
    uint tiles_x;
    uint tiles_y;
} pc;

vec3 camera_position() {
    mat3 r = mat3(pc.world_to_camera);
    return -(transpose(r) * pc.world_to_camera[3].xyz);
}
