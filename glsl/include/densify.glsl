// Records and codes that densification's kernels (and the raster backward,
// which gathers the statistics) share; host: src/train/densify.rs and
// src/splat/raster.rs (STATS_FLOATS).
#ifndef DENSIFY_GLSL
#define DENSIFY_GLSL

// Per-surfel statistics, STATS_FLOATS floats per surfel, accumulated over the
// views since the last densification by raster/preprocess_backward.comp and
// read by densify/classify.comp. Offsets:
const uint STATS_GRAD = 0u;        // sum of |dL/d(2D centre)| in NDC units, one term per view
const uint STATS_SEEN = 1u;        // views that saw the surfel (tiles_touched > 0)
const uint STATS_MAX_RADIUS = 2u;  // largest screen radius, pixels
const uint STATS_FLOATS = 3u;

// Bits of actions[i] (classify writes, expand reads).
const uint ACTION_KEEP = 1u;   // keep a copy
const uint ACTION_CLONE = 2u;  // add a clone
const uint ACTION_SPLIT = 4u;  // replace by two split children

// kinds[j] of a new slot (expand writes; gather and split read).
const uint KIND_KEPT = 0u;     // the old surfel's copy
const uint KIND_CLONE = 1u;
const uint KIND_SPLIT_0 = 2u;  // first split child; KIND_SPLIT_0 + 1u the second
const uint KIND_SPLIT_1 = 3u;

#endif
