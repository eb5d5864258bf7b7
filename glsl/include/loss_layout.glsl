// Layouts the loss kernels share between writer and reader (host:
// src/loss/mod.rs, `slot` and Scratch). Image buffers are planar: plane k of
// an H x W view at k * H*W, row-major.
#ifndef LOSS_LAYOUT_GLSL
#define LOSS_LAYOUT_GLSL

// loss[]: slot::COUNT floats, means, zeroed by the caller, added to.
const uint LOSS_PHOTOMETRIC = 0u;  // (1 - λ)·L1 + λ·(1 - SSIM): ssim_partials, photometric_grad
const uint LOSS_NORMAL = 1u;       // geometry
const uint LOSS_MASK = 2u;         // geometry
const uint LOSS_DISTORTION = 3u;   // geometry

// target: RGB planes 0..2 (the image over the background), then the mask.
const uint TARGET_MASK = 3u;

// SSIM statistics: SSIM_STATS planes per colour channel c, plane k at
// (SSIM_STATS c + k) H*W. ssim_prepare writes the raw values, two blur
// passes turn them into window means, ssim_partials reads those.
const uint SSIM_X = 0u;   // render x (blurred: mu_x)
const uint SSIM_Y = 1u;   // target y (mu_y)
const uint SSIM_XX = 2u;  // x² (E[x²])
const uint SSIM_YY = 3u;  // y² (E[y²])
const uint SSIM_XY = 4u;  // x·y (E[xy])
const uint SSIM_STATS = 5u;

// SSIM partials, each times dL/dS: SSIM_PARTIALS planes per colour channel,
// plane k at (SSIM_PARTIALS c + k) H*W. ssim_partials writes them, two blur
// passes filter them (the window's adjoint), photometric_grad reads them.
const uint SSIM_D_MU_X = 0u;  // dS/dmu_x
const uint SSIM_D_XX = 1u;    // dS/dE[x²]
const uint SSIM_D_XY = 2u;    // dS/dE[xy]
const uint SSIM_PARTIALS = 3u;

// dpoints: dL/d(dx) then dL/d(dy) of the back-projected depth map's central
// differences, xyz planes each (camera space). geometry writes, depth_grad reads.
const uint DPOINTS_DX = 0u;
const uint DPOINTS_DY = 3u;
const uint DPOINTS_PLANES = 6u;

#endif
