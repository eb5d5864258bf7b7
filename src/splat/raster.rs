//! The surfel rasterizer on the GPU: preprocess → depth sort of surfels →
//! per-tile key emission (scan for offsets) → stable sort by tile → tile
//! ranges → forward raster; backward: raster backward (per-surfel gradients
//! by subgroup sums + float atomics) → preprocess backward.
//!
//! Depth is sorted once per surfel and the (tile, surfel) pairs are emitted in
//! that order, so the pair sort needs only the tile bits (e.g. 12 for
//! 800x800) instead of a 64-bit (tile, depth) key: 8 radix passes over the
//! surfels plus ceil(bits/4) over the pairs.
//!
//! Pair counts are only known on the GPU. The pair buffers have a capacity;
//! emission drops what does not fit and `finish_frame` (after the submit)
//! grows them and says the frame must be recorded again.
use super::{channel, tile_grid, ColorModel, Surfels, PIXEL_CENTRE, TILE};
use crate::camera::Camera;
use crate::gpu::{self, Binding, Buffer, Context, Grid, Pipeline, Recorder, Specialization};
use crate::prims::{Count, GridFromCount, RadixSort, Scan, ScanConfig, SortConfig};
use std::any::Any;

const WORKGROUP: u32 = 256;
/// Floats per surfel of the Projected record (glsl/include/surfel.glsl).
const PROJECTED_FLOATS: usize = 20;
/// Floats per surfel of the raster backward's accumulators (V_PROJECTED).
const V_PROJECTED: usize = 18;
/// Floats per surfel of the densification statistics: sum of NDC centre
/// gradient norms, times seen, max screen radius.
pub const STATS_FLOATS: usize = 3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    pub background: [f32; 3],
    /// Active SH degree (0..=3); ignored for RGB colours.
    pub sh_degree: u32,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            background: [0.0; 3],
            sh_degree: 3,
        }
    }
}

crate::shader_struct! {
    /// glsl/include/camera_push.glsl
    pub struct PreprocessPush {
        pub world_to_camera: [f32; 16],
        pub intrinsics: [f32; 4],
        pub count: u32,
        pub sh_degree: u32,
        pub color_stride: u32,
        pub width: u32,
        pub height: u32,
        pub tiles_x: u32,
        pub tiles_y: u32,
    }
}

crate::shader_struct! {
    /// glsl/include/raster_push.glsl
    pub struct RasterPush {
        pub width: u32,
        pub height: u32,
        pub tiles_x: u32,
        pub tiles_y: u32,
        pub background: [f32; 4],
    }
}

crate::shader_struct! {
    pub struct GatherPush { pub count: u32 }
}

crate::shader_struct! {
    pub struct EmitPush { pub count: u32, pub capacity: u32, pub tiles_x: u32, pub tiles_y: u32 }
}

/// Surfel parameters (or their gradients) on the GPU, the layout of `Surfels`.
pub struct SurfelBuffers {
    pub means: Buffer<f32>,
    pub quats: Buffer<f32>,
    pub log_scales: Buffer<f32>,
    pub opacity_logits: Buffer<f32>,
    pub colors: Buffer<f32>,
    pub count: usize,
    pub color_model: ColorModel,
}

impl SurfelBuffers {
    /// Buffers for `count` surfels; contents undefined.
    pub fn new(
        ctx: &Context,
        name: &str,
        count: usize,
        color_model: ColorModel,
    ) -> gpu::Result<Self> {
        let b = |what: &str, per: usize| Buffer::new(ctx, &format!("{name} {what}"), count * per);
        Ok(Self {
            means: b("means", 3)?,
            quats: b("quats", 4)?,
            log_scales: b("log_scales", 2)?,
            opacity_logits: b("opacity_logits", 1)?,
            colors: b("colors", color_model.stride())?,
            count,
            color_model,
        })
    }

    pub fn from_surfels(ctx: &Context, name: &str, s: &Surfels) -> gpu::Result<Self> {
        let buffers = Self::new(ctx, name, s.len(), s.color_model)?;
        buffers.upload(s)?;
        Ok(buffers)
    }

    pub fn upload(&self, s: &Surfels) -> gpu::Result<()> {
        for (buffer, (_, data, _)) in self.all().into_iter().zip(s.arrays()) {
            buffer.upload(data)?;
        }
        Ok(())
    }

    pub fn download(&self) -> gpu::Result<Surfels> {
        self.download_with_colors(&self.colors)
    }

    /// The geometry from these buffers, the colours from `colors` (a
    /// deformed set draws with its canonical colours).
    pub fn download_with_colors(&self, colors: &Buffer<f32>) -> gpu::Result<Surfels> {
        Ok(Surfels {
            means: self.means.download()?,
            quats: self.quats.download()?,
            log_scales: self.log_scales.download()?,
            opacity_logits: self.opacity_logits.download()?,
            colors: colors.download()?,
            color_model: self.color_model,
        })
    }

    /// Records zeroing every array (e.g. gradients before a backward).
    pub fn record_zero(&self, rec: &mut Recorder) {
        for b in self.all() {
            rec.fill(b, 0);
        }
    }

    pub fn all(&self) -> [&Buffer<f32>; 5] {
        [
            &self.means,
            &self.quats,
            &self.log_scales,
            &self.opacity_logits,
            &self.colors,
        ]
    }
}

/// Borrowed surfel arrays as the kernels read them: e.g. deformed geometry
/// with canonical colours.
#[derive(Clone, Copy)]
pub struct SurfelSet<'a> {
    pub means: &'a Buffer<f32>,
    pub quats: &'a Buffer<f32>,
    pub log_scales: &'a Buffer<f32>,
    pub opacity_logits: &'a Buffer<f32>,
    pub colors: &'a Buffer<f32>,
    pub count: usize,
    pub color_model: ColorModel,
}

impl SurfelSet<'_> {
    /// Means, quats, log-scales and opacity logits, in the order
    /// `glsl/include/surfel_buffers.glsl` declares them.
    /// The geometry buffers as the blocks `prefix`Means .. `prefix`OpacityLogits
    /// (glsl/include/surfel_buffers.glsl).
    pub fn geometry_bindings(&self, prefix: &'static str) -> [Binding; 4] {
        [
            self.means.bind("Means"),
            self.quats.bind("Quats"),
            self.log_scales.bind("LogScales"),
            self.opacity_logits.bind("OpacityLogits"),
        ]
        .map(|b| b.prefixed(prefix))
    }
}

impl SurfelBuffers {
    pub fn set(&self) -> SurfelSet<'_> {
        SurfelSet {
            means: &self.means,
            quats: &self.quats,
            log_scales: &self.log_scales,
            opacity_logits: &self.opacity_logits,
            colors: &self.colors,
            count: self.count,
            color_model: self.color_model,
        }
    }
}

/// Image size of a recorded frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameSize {
    pub width: u32,
    pub height: u32,
}

/// What `finish_frame` learned from the GPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RenderedFrame {
    /// Surfel-tile pairs the frame needed.
    pub pairs: u32,
    /// True when they did not fit: the buffers have grown, record again.
    pub overflowed: bool,
    /// Surfels in the longest tile list.
    pub longest_tile: u32,
}

/// Per-surfel working buffers, sized for `capacity` surfels.
struct SurfelStage {
    capacity: usize,
    projected: Buffer<f32>,
    tiles_touched: Buffer<u32>,
    /// Each surfel's TileCover (surfel.glsl, 16 u32), from the preprocess
    /// for the key emission.
    covers: Buffer<u32>,
    depth_keys: Buffer<u32>,
    surfel_ids: Buffer<u32>,
    touched_sorted: Buffer<u32>,
    offsets: Buffer<u32>,
    v_projected: Buffer<f32>,
    depth_sort: RadixSort,
    scan: Scan,
}

/// Surfel-tile pair buffers.
struct PairStage {
    capacity: usize,
    tile_keys: Buffer<u32>,
    surfel_from_entry: Buffer<u32>,
    tile_sort: RadixSort,
    grid: GridFromCount,
}

/// Per-image buffers.
struct ImageStage {
    size: FrameSize,
    ranges: Buffer<u32>,
    maps: Buffer<f32>,
    contributors: Buffer<u32>,
}

pub struct Rasterizer {
    ctx: Context,
    preprocess: Pipeline<PreprocessPush>,
    gather: Pipeline<GatherPush>,
    emit: Pipeline<EmitPush>,
    ranges: Pipeline<()>,
    forward: Pipeline<RasterPush>,
    backward: Pipeline<RasterPush>,
    preprocess_backward: Pipeline<PreprocessPush>,
    counts: Buffer<u32>,
    surfels: Option<SurfelStage>,
    pairs: PairStage,
    image: Option<ImageStage>,
    /// Buffers replaced while a recorded frame may still use them; freed by `finish_frame`.
    retired: Vec<Box<dyn Any>>,
    /// Forwards recorded so far: a `ForwardRecord` is valid while its
    /// number is the latest (the next forward reuses the buffers).
    forwards: u64,
}

/// What a recorded forward leaves for its backward: its push constants and
/// which forward it was. `record_backward` takes it, so a backward cannot
/// be recorded without its forward, nor after another forward replaced it.
#[derive(Clone, Copy)]
pub struct ForwardRecord {
    number: u64,
    pre: PreprocessPush,
    raster: RasterPush,
}

impl Rasterizer {
    /// A rasterizer whose forward and backward run the device's best pixels
    /// per invocation: CPU drivers run each shared-memory load, subgroup sum
    /// and atomic one lane at a time, so a whole 16-pixel tile column per
    /// invocation amortises them best there; GPUs keep two (128 invocations
    /// per tile).
    pub fn new(ctx: &Context) -> gpu::Result<Self> {
        Self::with_pixels(ctx, if ctx.info().is_gpu() { 2 } else { 16 })
    }

    /// A rasterizer whose forward and backward give each invocation `pixels`
    /// pixels of a tile column (1, 2, 4, 8 or 16); the forward's planes are
    /// the same, the gradients agree to float rounding (the sums run in
    /// another order).
    pub fn with_pixels(ctx: &Context, pixels: u32) -> gpu::Result<Self> {
        if !(pixels.is_power_of_two() && pixels <= TILE) {
            return Err(gpu::GpuError::Unsupported {
                kernel: "raster/forward, raster/backward".into(),
                problem: format!("{pixels} pixels per invocation: a power of two up to {TILE}"),
            });
        }
        let spec = Specialization::workgroup(WORKGROUP);
        let per_tile = Specialization::workgroup(TILE * TILE / pixels).with(1, pixels);
        Ok(Self {
            ctx: ctx.clone(),
            preprocess: Pipeline::new(ctx, "raster/preprocess", &spec)?,
            gather: Pipeline::new(ctx, "raster/gather_touched", &spec)?,
            emit: Pipeline::new(ctx, "raster/emit_keys", &spec)?,
            ranges: Pipeline::new(ctx, "raster/tile_ranges", &spec)?,
            forward: Pipeline::new(ctx, "raster/forward", &per_tile)?,
            backward: Pipeline::new(ctx, "raster/backward", &per_tile)?,
            preprocess_backward: Pipeline::new(ctx, "raster/preprocess_backward", &spec)?,
            counts: Buffer::new(ctx, "raster pair counts", 3)?,
            surfels: None,
            pairs: Self::pair_stage(ctx, 1 << 16)?,
            image: None,
            retired: Vec::new(),
            forwards: 0,
        })
    }

    fn pair_stage(ctx: &Context, capacity: usize) -> gpu::Result<PairStage> {
        Ok(PairStage {
            capacity,
            tile_keys: Buffer::new(ctx, "raster tile keys", capacity)?,
            surfel_from_entry: Buffer::new(ctx, "raster surfel_from_entry", capacity)?,
            tile_sort: RadixSort::new(ctx, capacity, SortConfig::for_device(ctx.info()))?,
            grid: GridFromCount::new(ctx, "tile ranges", capacity)?,
        })
    }

    fn surfel_stage(ctx: &Context, capacity: usize) -> gpu::Result<SurfelStage> {
        let u = |name: &str| Buffer::<u32>::new(ctx, name, capacity);
        Ok(SurfelStage {
            capacity,
            projected: Buffer::new(ctx, "raster projected", capacity * PROJECTED_FLOATS)?,
            tiles_touched: u("raster tiles_touched")?,
            covers: Buffer::new(ctx, "raster tile covers", capacity * 16)?,
            depth_keys: u("raster depth keys")?,
            surfel_ids: u("raster surfel ids")?,
            touched_sorted: u("raster touched (depth order)")?,
            offsets: u("raster pair offsets")?,
            v_projected: Buffer::new(ctx, "raster v_projected", capacity * V_PROJECTED)?,
            depth_sort: RadixSort::new(ctx, capacity, SortConfig::for_device(ctx.info()))?,
            scan: Scan::new(ctx, capacity, ScanConfig::default())?,
        })
    }

    /// Grows the pair buffers up front (e.g. from a previous frame's count).
    pub fn reserve_pairs(&mut self, pairs: usize) -> gpu::Result<()> {
        if pairs > self.pairs.capacity {
            let capacity = pairs + pairs / 4;
            let old = std::mem::replace(&mut self.pairs, Self::pair_stage(&self.ctx, capacity)?);
            self.retired.push(Box::new(old));
        }
        Ok(())
    }

    pub fn pair_capacity(&self) -> usize {
        self.pairs.capacity
    }

    /// Sets the pair capacity exactly (a resumed run continues with the
    /// capacity it had, so overflowing frames recur where they did).
    pub fn set_pair_capacity(&mut self, capacity: usize) -> gpu::Result<()> {
        if capacity != self.pairs.capacity {
            let old = std::mem::replace(
                &mut self.pairs,
                Self::pair_stage(&self.ctx, capacity.max(1))?,
            );
            self.retired.push(Box::new(old));
        }
        Ok(())
    }

    fn prepare(&mut self, count: usize, size: FrameSize) -> gpu::Result<()> {
        if self.surfels.as_ref().is_none_or(|s| s.capacity < count) {
            let capacity = count.max(1024).next_power_of_two();
            let new = Self::surfel_stage(&self.ctx, capacity)?;
            if let Some(old) = self.surfels.replace(new) {
                self.retired.push(Box::new(old));
            }
        }
        if self.image.as_ref().is_none_or(|i| i.size != size) {
            let (tx, ty) = tile_grid(size.width, size.height);
            let pixels = (size.width * size.height) as usize;
            let new = ImageStage {
                size,
                // One more for the sentinel tile (emit_keys.comp).
                ranges: Buffer::new(&self.ctx, "raster tile ranges", 2 * (tx * ty + 1) as usize)?,
                maps: Buffer::new(&self.ctx, "raster maps", channel::ALL * pixels)?,
                contributors: Buffer::new(&self.ctx, "raster contributors", 2 * pixels)?,
            };
            if let Some(old) = self.image.replace(new) {
                self.retired.push(Box::new(old));
            }
        }
        Ok(())
    }

    /// The output planes of the last frame (`channel::ALL` x H x W).
    pub fn maps(&self) -> Option<&Buffer<f32>> {
        self.image.as_ref().map(|i| &i.maps)
    }

    /// Per surfel of the last frame: tiles its bounding box touches (0: culled).
    pub fn tiles_touched(&self) -> Option<&Buffer<u32>> {
        self.surfels.as_ref().map(|s| &s.tiles_touched)
    }

    /// Per pixel of the last frame: the last contributor's list position + 1,
    /// then (second plane) the median-depth contributor's (0: none).
    pub fn contributors(&self) -> Option<&Buffer<u32>> {
        self.image.as_ref().map(|i| &i.contributors)
    }

    /// Records the forward pass of `surfels` seen by `camera`; the record
    /// is what its backward takes.
    pub fn record_forward(
        &mut self,
        rec: &mut Recorder,
        surfels: &SurfelSet,
        camera: &Camera,
        settings: &RenderSettings,
    ) -> gpu::Result<ForwardRecord> {
        let size = FrameSize {
            width: camera.width,
            height: camera.height,
        };
        if size.width == 0 || size.height == 0 {
            return Err(gpu::GpuError::BufferSize {
                name: "camera".into(),
                problem: format!("image size {}x{}", size.width, size.height),
            });
        }
        let count = surfels.count;
        self.prepare(count, size)?;
        let (tiles_x, tiles_y) = tile_grid(size.width, size.height);
        let w2c = camera.world_to_camera.as_mat4().to_cols_array();
        let pre = PreprocessPush {
            world_to_camera: w2c,
            intrinsics: [
                camera.fx as f32,
                camera.fy as f32,
                (camera.cx - PIXEL_CENTRE) as f32,
                (camera.cy - PIXEL_CENTRE) as f32,
            ],
            count: count as u32,
            sh_degree: settings.sh_degree.min(3),
            color_stride: surfels.color_model.stride() as u32,
            width: size.width,
            height: size.height,
            tiles_x,
            tiles_y,
        };
        let [r, g, b] = settings.background;
        let raster = RasterPush {
            width: size.width,
            height: size.height,
            tiles_x,
            tiles_y,
            background: [r, g, b, 0.0],
        };
        self.forwards += 1;
        let record = ForwardRecord {
            number: self.forwards,
            pre,
            raster,
        };
        self.record_preprocess(rec, surfels, &pre)?;
        self.record_pairs(rec, count, tiles_x, tiles_y)?;
        self.record_tile_ranges(rec, tiles_x, tiles_y)?;
        let s = self.surfels.as_ref().unwrap();
        let p = &self.pairs;
        let img = self.image.as_ref().unwrap();
        rec.pass(
            "raster forward",
            &self.forward,
            &[
                s.projected.bind("In"),
                p.surfel_from_entry.bind("EntrySurfels"),
                img.ranges.bind("Ranges"),
                img.maps.bind("Maps"),
                img.contributors.bind("Contributors"),
                self.counts.bind("Counts"),
            ],
            &raster,
            Grid::Groups((tiles_x * tiles_y) as u64),
        )?;
        Ok(record)
    }

    /// Projects the surfels and sorts them by depth.
    fn record_preprocess(
        &self,
        rec: &mut Recorder,
        surfels: &SurfelSet,
        pre: &PreprocessPush,
    ) -> gpu::Result<()> {
        let count = surfels.count;
        let s = self.surfels.as_ref().unwrap();
        let img = self.image.as_ref().unwrap();
        let groups = (count as u64).div_ceil(WORKGROUP as u64);
        rec.begin_scope("preprocess");
        rec.fill(&self.counts, 0);
        rec.fill(&img.ranges, 0);
        rec.run(
            &self.preprocess,
            &[
                &surfels.geometry_bindings("")[..],
                &[
                    surfels.colors.bind("Colors"),
                    s.projected.bind("Out"),
                    s.tiles_touched.bind("TilesTouched"),
                    s.depth_keys.bind("DepthKeys"),
                    s.surfel_ids.bind("SurfelIds"),
                    s.covers.bind("Covers"),
                ],
            ]
            .concat(),
            pre,
            Grid::Groups(groups),
        )?;
        rec.end_scope();

        rec.begin_scope("depth sort");
        s.depth_sort.record(
            rec,
            &s.depth_keys,
            &s.surfel_ids,
            Count::Host(count as u32),
            32,
        )?;
        rec.end_scope();

        Ok(())
    }

    /// One (tile, surfel) pair per tile each surfel touches, in depth order.
    fn record_pairs(
        &self,
        rec: &mut Recorder,
        count: usize,
        tiles_x: u32,
        tiles_y: u32,
    ) -> gpu::Result<()> {
        let s = self.surfels.as_ref().unwrap();
        let p = &self.pairs;
        let groups = (count as u64).div_ceil(WORKGROUP as u64);
        rec.begin_scope("emit pairs");
        rec.run(
            &self.gather,
            &[
                s.surfel_ids.bind("SurfelIds"),
                s.tiles_touched.bind("TilesTouched"),
                s.touched_sorted.bind("TouchedSorted"),
            ],
            &GatherPush {
                count: count as u32,
            },
            Grid::Groups(groups),
        )?;
        s.scan.record(
            rec,
            &s.touched_sorted,
            &s.offsets,
            Count::Host(count as u32),
        )?;
        rec.run(
            &self.emit,
            &[
                s.surfel_ids.bind("SurfelIds"),
                s.touched_sorted.bind("TouchedSorted"),
                s.offsets.bind("Offsets"),
                s.covers.bind("Covers"),
                p.tile_keys.bind("TileKeys"),
                p.surfel_from_entry.bind("EntrySurfels"),
                self.counts.bind("Counts"),
            ],
            &EmitPush {
                count: count as u32,
                capacity: p.capacity as u32,
                tiles_x,
                tiles_y,
            },
            Grid::Groups(groups),
        )?;
        rec.end_scope();

        Ok(())
    }

    /// The emitted pairs sorted by tile (depth order within a tile is the
    /// depth sort's, kept by the stable radix sort) and each tile's range.
    fn record_tile_ranges(
        &self,
        rec: &mut Recorder,
        tiles_x: u32,
        tiles_y: u32,
    ) -> gpu::Result<()> {
        let p = &self.pairs;
        let img = self.image.as_ref().unwrap();
        rec.begin_scope("tile sort");
        // Keys run to the sentinel tile, tiles_x * tiles_y.
        let tile_bits = 32 - (tiles_x * tiles_y).leading_zeros();
        p.tile_sort.record(
            rec,
            &p.tile_keys,
            &p.surfel_from_entry,
            Count::Gpu(&self.counts, 1),
            tile_bits.max(1),
        )?;
        rec.end_scope();

        rec.begin_scope("tile ranges");
        p.grid.record(
            rec,
            Count::Gpu(&self.counts, 1),
            WORKGROUP,
            0,
            "tile ranges",
        )?;
        rec.run(
            &self.ranges,
            &[
                p.tile_keys.bind("TileKeys"),
                img.ranges.bind("Ranges"),
                p.grid.meta().bind("Meta"),
            ],
            &(),
            Grid::Indirect(p.grid.meta(), 0),
        )?;
        rec.end_scope();

        Ok(())
    }

    /// Records the backward of `forward` (the latest recorded): `v_maps`
    /// holds dL/d(plane) for the first `channel::OUTPUTS` planes; parameter
    /// gradients are ADDED to `grads` and statistics to `stats`
    /// (`STATS_FLOATS` per surfel).
    pub fn record_backward(
        &mut self,
        rec: &mut Recorder,
        forward: &ForwardRecord,
        surfels: &SurfelSet,
        v_maps: &Buffer<f32>,
        grads: &SurfelSet,
        stats: &Buffer<f32>,
    ) -> gpu::Result<()> {
        if forward.number != self.forwards {
            return Err(gpu::GpuError::StaleRecord {
                what: "rasterizer backward",
            });
        }
        let (pre, raster) = (forward.pre, forward.raster);
        let count = surfels.count;
        let img = self.image.as_ref().unwrap();
        let pixels = (img.size.width * img.size.height) as usize;
        let checks: [(&str, usize, usize); 3] = [
            (v_maps.name(), v_maps.len(), channel::OUTPUTS * pixels),
            (stats.name(), stats.len(), STATS_FLOATS * count),
            (grads.means.name(), grads.count, count),
        ];
        for (name, len, need) in checks {
            if len < need || pre.count as usize != count {
                return Err(gpu::GpuError::BufferSize {
                    name: name.into(),
                    problem: format!(
                        "{len} elements, {need} needed for {count} surfels at {}x{} (forward had {} surfels)",
                        img.size.width, img.size.height, pre.count
                    ),
                });
            }
        }
        let s = self.surfels.as_ref().unwrap();
        let p = &self.pairs;
        rec.begin_scope("raster backward");
        rec.fill(&s.v_projected, 0);
        rec.run(
            &self.backward,
            &[
                s.projected.bind("In"),
                p.surfel_from_entry.bind("EntrySurfels"),
                img.ranges.bind("Ranges"),
                img.maps.bind("Maps"),
                img.contributors.bind("Contributors"),
                v_maps.bind("Cotangents"),
                s.v_projected.bind("VProjected"),
            ],
            &raster,
            Grid::Groups((raster.tiles_x * raster.tiles_y) as u64),
        )?;
        rec.end_scope();
        rec.begin_scope("preprocess backward");
        rec.run(
            &self.preprocess_backward,
            &[
                &[
                    surfels.means.bind("Means"),
                    surfels.quats.bind("Quats"),
                    surfels.log_scales.bind("LogScales"),
                    surfels.colors.bind("Colors"),
                    s.projected.bind("In"),
                    s.tiles_touched.bind("TilesTouched"),
                    s.v_projected.bind("VProjected"),
                ][..],
                &grads.geometry_bindings("V"),
                &[grads.colors.bind("VColors"), stats.bind("Stats")],
            ]
            .concat(),
            &pre,
            Grid::Groups((count as u64).div_ceil(WORKGROUP as u64)),
        )?;
        rec.end_scope();
        Ok(())
    }

    /// Call after the submit of a recorded frame: frees replaced buffers,
    /// reads the pair count and grows the pair buffers if it overflowed.
    /// Fails when a tile's list is longer than the device's loop budget lets
    /// a pixel walk (lavapipe), rather than returning a silently cut image.
    pub fn finish_frame(&mut self) -> gpu::Result<RenderedFrame> {
        self.retired.clear();
        let counts = self.counts.download()?;
        let (pairs, longest_tile) = (counts[0], counts[2]);
        if let Some(budget) = self.ctx.info().loop_budget() {
            // A pixel runs about one loop iteration per list entry, plus batches.
            let limit = budget - budget / 8;
            if longest_tile > limit {
                return Err(gpu::GpuError::DeviceLimit(format!(
                    "a 16x16 tile holds {longest_tile} surfels; {} stops shader loops after {budget} iterations, so the image would be cut short (at most {limit} per tile here): use fewer or smaller surfels or a lower resolution",
                    self.ctx.info().name
                )));
            }
        }
        let overflowed = pairs as usize > self.pairs.capacity;
        if overflowed {
            self.reserve_pairs(pairs as usize)?;
            self.retired.clear();
        }
        Ok(RenderedFrame {
            pairs,
            overflowed,
            longest_tile,
        })
    }

    /// Renders one view and waits: the output planes, re-recording once the
    /// pair buffers have grown if the first try overflowed.
    pub fn render(
        &mut self,
        rec: &mut Recorder,
        surfels: &SurfelSet,
        camera: &Camera,
        settings: &RenderSettings,
    ) -> gpu::Result<Vec<f32>> {
        loop {
            let _ = self.record_forward(rec, surfels, camera, settings)?;
            rec.submit()?;
            if !self.finish_frame()?.overflowed {
                return self.maps().unwrap().download();
            }
        }
    }
}
