/* st2dgs-vk C ABI: train, render and mesh space-time 2D Gaussian surfels.
 *
 * Link with libst2dgs_vk.so (cdylib) or libst2dgs_vk.a (staticlib; also
 * link -lvulkan -lpthread -ldl -lm).
 *
 * Conventions
 * - Every function that can fail returns an st2dgs_status; ST2DGS_OK is 0.
 *   st2dgs_last_error() gives the message of the last call made on this
 *   thread (an empty string after success); it stays valid until the next
 *   st2dgs call on the same thread.
 * - Handles are opaque, created by *_create / *_open / *_load and freed by
 *   the matching *_destroy (which accepts NULL). A NULL handle, NULL output
 *   pointer or wrongly sized buffer is rejected with
 *   ST2DGS_INVALID_ARGUMENT; nothing is written to outputs on failure.
 * - No panic or exception crosses this boundary (ST2DGS_INTERNAL instead).
 * - Cameras use OpenCV axes (x right, y down, z forward); pixel (i, j) has
 *   its centre at (i + 0.5, j + 0.5); world_to_camera is row-major 4x4.
 * - Times are normalised to [0, 1].
 *
 * Thread safety
 * - A context and every object made from it may be used by one thread at a
 *   time: calls on objects of one context must not overlap, except
 *   st2dgs_trainer_cancel, which may be called from any thread while
 *   st2dgs_trainer_step runs (not while the trainer is destroyed).
 *   Different contexts are independent.
 * - Objects keep their context alive internally: destroying a context
 *   before its objects is allowed.
 */
#ifndef ST2DGS_H
#define ST2DGS_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef enum st2dgs_status {
    ST2DGS_OK = 0,
    ST2DGS_INVALID_ARGUMENT = 1, /* NULL, wrong size, an argument out of range */
    ST2DGS_IO = 2,               /* a file or folder missing or unreadable */
    ST2DGS_DEVICE = 3,           /* Vulkan device missing, lacking a feature, too small or failing; training diverged */
    ST2DGS_CANCELLED = 4,        /* st2dgs_trainer_cancel or the progress callback stopped training */
    ST2DGS_INTERNAL = 5,         /* a bug: please report the message */
    ST2DGS_CONFIG = 6,           /* config_json: not JSON, an unknown key, a wrong type or value */
    ST2DGS_DATA = 7              /* files that read but do not make a dataset (or its initialisation) */
} st2dgs_status;

typedef struct st2dgs_context st2dgs_context;
typedef struct st2dgs_dataset st2dgs_dataset;
typedef struct st2dgs_trainer st2dgs_trainer;
typedef struct st2dgs_model st2dgs_model;
typedef struct st2dgs_mesh st2dgs_mesh;

typedef struct st2dgs_camera {
    uint32_t width;
    uint32_t height;
    double fx, fy, cx, cy;
    double world_to_camera[16]; /* row-major */
} st2dgs_camera;

typedef struct st2dgs_progress {
    uint64_t iteration; /* iterations done over both stages */
    uint64_t total;
    double loss;
    double psnr;        /* of the step's training view */
    uint64_t surfels;
} st2dgs_progress;

/* Called after every iteration; return non-zero to cancel. */
typedef int (*st2dgs_progress_fn)(void *user_data, const st2dgs_progress *progress);

const char *st2dgs_last_error(void);

/* device: an index or name substring (NULL: discrete > integrated > CPU, or
 * ST2DGS_DEVICE); validation non-zero turns the Khronos validation layer on. */
int st2dgs_context_create(const char *device, int validation, st2dgs_context **out_context);
void st2dgs_context_destroy(st2dgs_context *context);

/* A dataset folder's training views (D-NeRF, Panoptic, nerfstudio, COLMAP,
 * N3DV or HyperNeRF: README, "Datasets"), downscaled to max_side pixels on
 * the longest side (0: native; otherwise at least 16). */
int st2dgs_dataset_open(st2dgs_context *context, const char *path, uint32_t max_side, st2dgs_dataset **out_dataset);
/* The built-in synthetic multi-view scene (64x48, 8 cameras, 4 timestamps),
 * written to folder unless it is there already. */
int st2dgs_dataset_builtin(st2dgs_context *context, const char *folder, st2dgs_dataset **out_dataset);
/* An empty dataset filled from memory with st2dgs_dataset_add_view. */
int st2dgs_dataset_create(st2dgs_context *context, st2dgs_dataset **out_dataset);
/* rgba: rgba_len = 4 x width x height bytes, RGBA8 row-major; alpha is the
 * foreground mask when has_mask is non-zero. The data is copied. */
int st2dgs_dataset_add_view(st2dgs_dataset *dataset, const st2dgs_camera *camera, float time, const uint8_t *rgba,
                            size_t rgba_len, int has_mask);
int st2dgs_dataset_view_count(st2dgs_dataset *dataset, uint32_t *out_count);
int st2dgs_dataset_camera(st2dgs_dataset *dataset, uint32_t index, st2dgs_camera *out_camera);
void st2dgs_dataset_destroy(st2dgs_dataset *dataset);

/* config_json: a JSON object of the train command's config keys (its
 * "preset" key picks the base), or NULL / "" for the default preset (quick
 * on CPU devices, paper on GPUs). Unknown keys are errors. */
int st2dgs_trainer_create(st2dgs_dataset *dataset, const char *config_json, st2dgs_trainer **out_trainer);
/* Runs up to `iterations` more iterations (fewer when training ends);
 * progress may be NULL. */
int st2dgs_trainer_step(st2dgs_trainer *trainer, uint32_t iterations, st2dgs_progress_fn progress, void *user_data);
/* Stops the running st2dgs_trainer_step before its next iteration, or the
 * next call when none runs (ST2DGS_CANCELLED); each cancel stops one call. */
int st2dgs_trainer_cancel(st2dgs_trainer *trainer);
int st2dgs_trainer_progress(st2dgs_trainer *trainer, uint64_t *out_done, uint64_t *out_total);
/* The model as trained so far (a copy; training may go on). */
int st2dgs_trainer_model(st2dgs_trainer *trainer, st2dgs_model **out_model);
void st2dgs_trainer_destroy(st2dgs_trainer *trainer);

int st2dgs_model_save(st2dgs_model *model, const char *path);
/* A file from st2dgs_model_save or a training run's checkpoint.bin. */
int st2dgs_model_load(st2dgs_context *context, const char *path, st2dgs_model **out_model);
/* rgba: rgba_len = 4 x width x height floats, interleaved RGBA, alpha = coverage. */
int st2dgs_model_render(st2dgs_model *model, const st2dgs_camera *camera, float time, float *rgba, size_t rgba_len);
/* TSDF fusion of the dataset's cameras (plus interpolated views) at `time`,
 * marching cubes, simplified within a quarter voxel (as `mesh`);
 * resolution: voxels along the longest side of the surfels' box (8..2048),
 * or 0 for a voxel of half the views' pixel footprint (as `mesh`'s auto). */
int st2dgs_model_mesh(st2dgs_model *model, st2dgs_dataset *dataset, float time, uint32_t resolution,
                      st2dgs_mesh **out_mesh);
/* Surfels deformed to `time` as a 2DGS PLY file. */
int st2dgs_model_export_ply(st2dgs_model *model, float time, const char *path);
void st2dgs_model_destroy(st2dgs_model *model);

/* Borrowed arrays, valid until st2dgs_mesh_destroy: 3 floats per vertex,
 * 3 vertex indices per triangle. */
int st2dgs_mesh_vertices(st2dgs_mesh *mesh, const float **out_xyz, size_t *out_count);
int st2dgs_mesh_triangles(st2dgs_mesh *mesh, const uint32_t **out_indices, size_t *out_count);
void st2dgs_mesh_destroy(st2dgs_mesh *mesh);

#ifdef __cplusplus
}
#endif

#endif /* ST2DGS_H */
