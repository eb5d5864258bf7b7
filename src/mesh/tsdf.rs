//! The narrow-band TSDF on the GPU: voxels in blocks of `BLOCK`³ over a box,
//! allocated only where rendered depth lands (within the truncation of a
//! surface), so that fine voxels cost memory in proportion to the surface's
//! area, not the box's volume. Two passes over the views: every view marks
//! the blocks its truncation band passes through
//! (`glsl/mesh/tsdf_mark.comp`), the marked blocks get slots
//! (`allocate`), then every view is folded into every allocated voxel
//! (`glsl/mesh/tsdf_integrate.comp`), as a dense volume would fold it.
use crate::camera::Camera;
use crate::gpu::{self, Buffer, Context, Grid, Pipeline, Recorder, Specialization};
use crate::render::DepthKind;

crate::shader_struct! {
    /// glsl/include/tsdf.glsl
    pub struct TsdfPush {
        pub row0: [f32; 4],
        pub row1: [f32; 4],
        pub row2: [f32; 4],
        pub intrinsics: [f32; 4],
        pub origin: [f32; 4],
        pub dims: [u32; 4],
        pub height: u32,
        pub trunc: f32,
        pub expected_depth: u32,
        pub pad: u32,
    }
}

const WORKGROUP: u32 = 256;
/// Voxels along a block's side (glsl/include/tsdf.glsl).
pub const BLOCK: u32 = 8;
/// Voxels per block.
pub const BLOCK_VOXELS: usize = (BLOCK * BLOCK * BLOCK) as usize;

/// Where a volume's voxels are and how far its band reaches.
#[derive(Clone, Copy, Debug)]
pub struct VolumeGrid {
    /// The corner of voxel (0, 0, 0).
    pub origin: [f32; 3],
    pub voxel: f32,
    /// Voxels along each axis, multiples of `BLOCK`.
    pub dims: [u32; 3],
    /// Truncation (world units).
    pub trunc: f32,
}

/// The first pass: the blocks the views' truncation bands pass through,
/// marked view by view, then allocated as a `TsdfVolume`.
pub struct BlockMarks {
    grid: VolumeGrid,
    /// [blocks of the grid, x fastest] 1 where a view marked the block.
    marks: Buffer<u32>,
    mark: Pipeline<TsdfPush>,
}

/// The allocated voxels and the views folded into them.
pub struct TsdfVolume {
    pub grid: VolumeGrid,
    /// Block coordinates of each slot.
    coords: Vec<[u32; 3]>,
    /// [slots] block coordinates (xyz, 0).
    blocks: Buffer<[u32; 4]>,
    tsdf: Buffer<f32>,
    weight: Buffer<f32>,
    colour: Buffer<u32>,
    integrate: Pipeline<TsdfPush>,
}

/// The marked blocks need more voxels than the device's buffers hold.
#[derive(Debug)]
pub struct BandTooLarge {
    pub blocks: usize,
    pub capacity: usize,
}

/// A downloaded volume: values at voxel centres origin + voxel·(i + 0.5),
/// stored per allocated block.
pub struct TsdfGrid {
    pub origin: [f32; 3],
    pub voxel: f32,
    /// Voxels along each axis, multiples of `BLOCK`.
    pub dims: [u32; 3],
    /// Block coordinates of each slot.
    pub blocks: Vec<[u32; 3]>,
    /// [blocks of the grid, x fastest] slot + 1, 0 where not allocated.
    block_slot: Vec<u32>,
    /// [slots, BLOCK³] (x fastest within a block): signed distance / trunc.
    pub tsdf: Vec<f32>,
    /// [slots, BLOCK³] views folded in (0: unobserved).
    pub weight: Vec<f32>,
    /// [slots, BLOCK³] RGBA8.
    pub colour: Vec<u32>,
}

fn block_dims(dims: [u32; 3]) -> [u32; 3] {
    dims.map(|d| d / BLOCK)
}

impl TsdfGrid {
    /// A grid of `dims` voxels (x fastest in `tsdf`, `weight`, `colour`),
    /// padded to whole blocks with unobserved voxels, every block allocated.
    pub fn from_dense(
        origin: [f32; 3],
        voxel: f32,
        dims: [u32; 3],
        tsdf: &[f32],
        weight: &[f32],
        colour: &[u32],
    ) -> Self {
        let padded = dims.map(|d| d.div_ceil(BLOCK) * BLOCK);
        let [bx, by, bz] = block_dims(padded);
        let blocks: Vec<[u32; 3]> = (0..bz)
            .flat_map(|z| (0..by).flat_map(move |y| (0..bx).map(move |x| [x, y, z])))
            .collect();
        let n = blocks.len() * BLOCK_VOXELS;
        let mut grid = Self {
            origin,
            voxel,
            dims: padded,
            block_slot: (1..=blocks.len() as u32).collect(),
            blocks,
            tsdf: vec![1.0; n],
            weight: vec![0.0; n],
            colour: vec![0; n],
        };
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let from = ((k * dims[1] + j) * dims[0] + i) as usize;
                    let to = grid.slot_index(i, j, k).unwrap();
                    grid.tsdf[to] = tsdf[from];
                    grid.weight[to] = weight[from];
                    grid.colour[to] = colour[from];
                }
            }
        }
        grid
    }

    /// Where voxel (i, j, k) is stored, if its block is allocated.
    pub fn slot_index(&self, i: u32, j: u32, k: u32) -> Option<usize> {
        if i >= self.dims[0] || j >= self.dims[1] || k >= self.dims[2] {
            return None;
        }
        let [bx, by, _] = block_dims(self.dims);
        let block = ((k / BLOCK * by + j / BLOCK) * bx + i / BLOCK) as usize;
        let slot = *self.block_slot.get(block)?;
        (slot > 0).then(|| {
            let local = ((k % BLOCK * BLOCK + j % BLOCK) * BLOCK + i % BLOCK) as usize;
            (slot as usize - 1) * BLOCK_VOXELS + local
        })
    }

    /// Voxel coordinates of storage index `at`.
    pub fn coords(&self, at: usize) -> [u32; 3] {
        let b = self.blocks[at / BLOCK_VOXELS];
        let l = (at % BLOCK_VOXELS) as u32;
        [
            b[0] * BLOCK + l % BLOCK,
            b[1] * BLOCK + (l / BLOCK) % BLOCK,
            b[2] * BLOCK + l / (BLOCK * BLOCK),
        ]
    }

    pub fn centre(&self, [i, j, k]: [u32; 3]) -> [f32; 3] {
        let o = self.origin;
        let v = self.voxel;
        [
            o[0] + v * (i as f32 + 0.5),
            o[1] + v * (j as f32 + 0.5),
            o[2] + v * (k as f32 + 0.5),
        ]
    }

    /// Bytes of the voxels (distance, weight, colour).
    pub fn voxel_bytes(&self) -> usize {
        self.tsdf.len() * 12
    }
}

impl VolumeGrid {
    /// The kernels' push constants for one view.
    fn push(&self, camera: &Camera, depth: DepthKind) -> TsdfPush {
        let m = camera.world_to_camera;
        let row = |r: usize| {
            [
                m.x_axis[r] as f32,
                m.y_axis[r] as f32,
                m.z_axis[r] as f32,
                m.w_axis[r] as f32,
            ]
        };
        TsdfPush {
            row0: row(0),
            row1: row(1),
            row2: row(2),
            intrinsics: [
                camera.fx as f32,
                camera.fy as f32,
                camera.cx as f32,
                camera.cy as f32,
            ],
            origin: [self.origin[0], self.origin[1], self.origin[2], self.voxel],
            dims: [self.dims[0], self.dims[1], self.dims[2], camera.width],
            height: camera.height,
            trunc: self.trunc,
            expected_depth: (depth == DepthKind::Expected) as u32,
            pad: 0,
        }
    }
}

impl BlockMarks {
    /// A volume over the box `lo..hi` (grown to whole blocks) with cubic
    /// voxels of side `voxel` and truncation `trunc` (world units), no block
    /// marked yet.
    pub fn new(
        ctx: &Context,
        lo: [f32; 3],
        hi: [f32; 3],
        voxel: f32,
        trunc: f32,
    ) -> gpu::Result<Self> {
        let dims = [0, 1, 2].map(|a| {
            (((hi[a] - lo[a]) / voxel).ceil() as u32)
                .max(2)
                .div_ceil(BLOCK)
                * BLOCK
        });
        let blocks = block_dims(dims).iter().map(|&d| d as usize).product();
        let marks = Buffer::new(ctx, "tsdf block marks", blocks)?;
        let mut rec = Recorder::new(ctx)?;
        rec.fill(&marks, 0);
        rec.submit()?;
        Ok(Self {
            grid: VolumeGrid {
                origin: lo,
                voxel,
                dims,
                trunc,
            },
            marks,
            mark: Pipeline::new(ctx, "mesh/tsdf_mark", &Specialization::workgroup(WORKGROUP))?,
        })
    }

    /// Blocks the device's buffers hold (each voxel buffer within
    /// `maxStorageBufferRange`).
    pub fn capacity(ctx: &Context) -> usize {
        (ctx.info().max_storage_buffer_range / 4) as usize / BLOCK_VOXELS
    }

    /// Records marking the blocks one view's truncation band passes through
    /// (`maps`: its rendered planes, `splat::channel` layout).
    pub fn record_mark(
        &self,
        rec: &mut Recorder,
        maps: &Buffer<f32>,
        camera: &Camera,
        depth: DepthKind,
    ) -> gpu::Result<()> {
        let pixels = (camera.width * camera.height) as u64;
        let push = self.grid.push(camera, depth);
        rec.run(
            &self.mark,
            &[maps.bind("Maps"), self.marks.bind("BlockSlot")],
            &push,
            Grid::Groups(pixels.div_ceil(WORKGROUP as u64)),
        )?;
        Ok(())
    }

    /// Gives every marked block a slot (in block order) and allocates its
    /// voxels: distance 1, weight 0. The inner Err when they would not fit
    /// the device's buffers.
    pub fn allocate(&self, ctx: &Context) -> gpu::Result<Result<TsdfVolume, BandTooLarge>> {
        let marks = self.marks.download()?;
        let [bx, by, _] = block_dims(self.grid.dims);
        let coords: Vec<[u32; 3]> = marks
            .iter()
            .enumerate()
            .filter(|(_, &m)| m != 0)
            .map(|(b, _)| {
                let b = b as u32;
                [b % bx, (b / bx) % by, b / (bx * by)]
            })
            .collect();
        let capacity = Self::capacity(ctx);
        if coords.len() > capacity {
            return Ok(Err(BandTooLarge {
                blocks: coords.len(),
                capacity,
            }));
        }
        // Buffers of at least one block, so that none is empty.
        let mut packed: Vec<[u32; 4]> = coords.iter().map(|c| [c[0], c[1], c[2], 0]).collect();
        packed.resize(packed.len().max(1), [0; 4]);
        let n = packed.len() * BLOCK_VOXELS;
        let volume = TsdfVolume {
            grid: self.grid,
            coords,
            blocks: Buffer::from_slice(ctx, "tsdf blocks", &packed)?,
            tsdf: Buffer::new(ctx, "tsdf", n)?,
            weight: Buffer::new(ctx, "tsdf weight", n)?,
            colour: Buffer::new(ctx, "tsdf colour", n)?,
            integrate: Pipeline::new(
                ctx,
                "mesh/tsdf_integrate",
                &Specialization::workgroup(WORKGROUP),
            )?,
        };
        let mut rec = Recorder::new(ctx)?;
        rec.fill(&volume.tsdf, 1.0f32.to_bits());
        rec.fill(&volume.weight, 0);
        rec.fill(&volume.colour, 0);
        rec.submit()?;
        Ok(Ok(volume))
    }
}

impl TsdfVolume {
    /// Allocated voxels.
    pub fn voxels(&self) -> usize {
        self.coords.len() * BLOCK_VOXELS
    }

    /// Records folding one view's rendered planes into the allocated voxels.
    pub fn record_integrate(
        &self,
        rec: &mut Recorder,
        maps: &Buffer<f32>,
        camera: &Camera,
        depth: DepthKind,
    ) -> gpu::Result<()> {
        if self.coords.is_empty() {
            return Ok(());
        }
        let push = self.grid.push(camera, depth);
        rec.run(
            &self.integrate,
            &[
                maps.bind("Maps"),
                self.blocks.bind("Blocks"),
                self.tsdf.bind("Tsdf"),
                self.weight.bind("Weight"),
                self.colour.bind("Colour"),
            ],
            &push,
            Grid::Groups((self.voxels() as u64).div_ceil(WORKGROUP as u64)),
        )?;
        Ok(())
    }

    pub fn download(&self) -> gpu::Result<TsdfGrid> {
        let n = self.voxels();
        let [bx, by, bz] = block_dims(self.grid.dims);
        let mut block_slot = vec![0u32; (bx * by * bz) as usize];
        for (slot, c) in self.coords.iter().enumerate() {
            block_slot[((c[2] * by + c[1]) * bx + c[0]) as usize] = slot as u32 + 1;
        }
        Ok(TsdfGrid {
            origin: self.grid.origin,
            voxel: self.grid.voxel,
            dims: self.grid.dims,
            blocks: self.coords.clone(),
            block_slot,
            tsdf: self.tsdf.download_prefix(n)?,
            weight: self.weight.download_prefix(n)?,
            colour: self.colour.download_prefix(n)?,
        })
    }
}
