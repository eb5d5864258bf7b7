//! The TSDF volume on the GPU: a dense voxel grid over a box (callers keep
//! the box tight around the surfels, which bounds memory), integrated one
//! rendered view at a time by `glsl/mesh/tsdf_integrate.comp`.
use crate::camera::Camera;
use crate::gpu::{self, Buffer, Context, Grid, Pipeline, Recorder, Specialization};
use crate::render::DepthKind;

crate::shader_struct! {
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

pub struct TsdfVolume {
    pub origin: [f32; 3],
    pub voxel: f32,
    pub dims: [u32; 3],
    pub trunc: f32,
    tsdf: Buffer<f32>,
    weight: Buffer<f32>,
    colour: Buffer<u32>,
    integrate: Pipeline<TsdfPush>,
}

/// A downloaded volume: values at voxel centres origin + voxel·(i + 0.5).
pub struct TsdfGrid {
    pub origin: [f32; 3],
    pub voxel: f32,
    pub dims: [u32; 3],
    pub tsdf: Vec<f32>,
    pub weight: Vec<f32>,
    pub colour: Vec<u32>,
}

impl TsdfGrid {
    pub fn index(&self, i: u32, j: u32, k: u32) -> usize {
        ((k * self.dims[1] + j) * self.dims[0] + i) as usize
    }

    pub fn centre(&self, i: u32, j: u32, k: u32) -> [f32; 3] {
        let o = self.origin;
        let v = self.voxel;
        [
            o[0] + v * (i as f32 + 0.5),
            o[1] + v * (j as f32 + 0.5),
            o[2] + v * (k as f32 + 0.5),
        ]
    }
}

impl TsdfVolume {
    /// A volume over the box `lo..hi` with cubic voxels of side `voxel` and
    /// truncation `trunc` (world units): distance 1, weight 0 everywhere.
    pub fn new(
        ctx: &Context,
        lo: [f32; 3],
        hi: [f32; 3],
        voxel: f32,
        trunc: f32,
    ) -> gpu::Result<Self> {
        let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / voxel).ceil() as u32).max(2));
        let n = dims.iter().map(|&d| d as usize).product::<usize>();
        let tsdf = Buffer::new(ctx, "tsdf", n)?;
        let weight = Buffer::new(ctx, "tsdf weight", n)?;
        let colour = Buffer::new(ctx, "tsdf colour", n)?;
        let mut rec = Recorder::new(ctx)?;
        rec.fill(&tsdf, 1.0f32.to_bits());
        rec.fill(&weight, 0);
        rec.fill(&colour, 0);
        rec.submit()?;
        Ok(Self {
            origin: lo,
            voxel,
            dims,
            trunc,
            tsdf,
            weight,
            colour,
            integrate: Pipeline::new(
                ctx,
                "mesh/tsdf_integrate",
                &Specialization::workgroup(WORKGROUP),
            )?,
        })
    }

    pub fn voxels(&self) -> usize {
        self.dims.iter().map(|&d| d as usize).product()
    }

    /// Records folding one view's rendered planes (`maps`, `splat::channel`
    /// layout, as the rasterizer writes them) into the volume.
    pub fn record_integrate(
        &self,
        rec: &mut Recorder,
        maps: &Buffer<f32>,
        camera: &Camera,
        depth: DepthKind,
    ) -> gpu::Result<()> {
        let m = camera.world_to_camera;
        let row = |r: usize| {
            [
                m.x_axis[r] as f32,
                m.y_axis[r] as f32,
                m.z_axis[r] as f32,
                m.w_axis[r] as f32,
            ]
        };
        let push = TsdfPush {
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
        };
        let groups = (self.voxels() as u64).div_ceil(WORKGROUP as u64);
        rec.run(
            &self.integrate,
            &[
                maps.bind("Maps"),
                self.tsdf.bind("Tsdf"),
                self.weight.bind("Weight"),
                self.colour.bind("Colour"),
            ],
            &push,
            Grid::Groups(groups),
        )?;
        Ok(())
    }

    pub fn download(&self) -> gpu::Result<TsdfGrid> {
        Ok(TsdfGrid {
            origin: self.origin,
            voxel: self.voxel,
            dims: self.dims,
            tsdf: self.tsdf.download()?,
            weight: self.weight.download()?,
            colour: self.colour.download()?,
        })
    }
}
