// Push constants of the loss kernels, mirrored by loss::LossPush.
layout(push_constant) uniform Push {
    vec4 intrinsics;     // fx, fy, cx, cy (pixel centres at i + 0.5)
    uint width;
    uint height;
    uint planes;         // blur: planes to filter
    uint direction;      // blur: 0 along x, 1 along y
    float ssim_weight;   // λ of (1 - λ)·L1 + λ·(1 - SSIM)
    float normal_weight;
    float mask_weight;
    float distortion_weight;
    uint median_depth;   // 1: normals from median depth, 0: expected depth
    uint use_mask;
} pc;

uint pixel_count() { return pc.width * pc.height; }
