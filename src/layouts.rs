//! Every kernel with the host struct of its push constants: the test suite
//! checks each against the SPIR-V and that no kernel is missing here.
use crate::bench::FmaPush;
use crate::deform::{DeformPush, RegularisePush};
use crate::gpu::{check_layout, Reflected, Result};
use crate::loss::LossPush;
use crate::mesh::TsdfPush;
use crate::optim::AdamPush;
use crate::prims::{DispatchArgsPush, RadixPush, ScanBlockPush, ScanReducePush, ScanSetupPush};
use crate::splat::{EmitPush, GatherPush, PreprocessPush, RasterPush};
use crate::train::{ClassifyPush, DensifyGatherPush, ExpandPush, ResetPush, SplitPush};

pub type LayoutCheck = fn(&str, &Reflected) -> Result<()>;

pub const HOST_LAYOUTS: &[(&str, LayoutCheck)] = &[
    ("prims/dispatch_args", check_layout::<DispatchArgsPush>),
    ("prims/scan_setup", check_layout::<ScanSetupPush>),
    ("prims/scan_reduce", check_layout::<ScanReducePush>),
    ("prims/scan_block", check_layout::<ScanBlockPush>),
    ("prims/radix_histogram", check_layout::<RadixPush>),
    ("prims/radix_scatter", check_layout::<RadixPush>),
    ("prims/compact_scatter", check_layout::<()>),
    ("raster/preprocess", check_layout::<PreprocessPush>),
    ("raster/gather_touched", check_layout::<GatherPush>),
    ("raster/emit_keys", check_layout::<EmitPush>),
    ("raster/tile_ranges", check_layout::<()>),
    ("raster/forward", check_layout::<RasterPush>),
    ("raster/backward", check_layout::<RasterPush>),
    ("raster/preprocess_backward", check_layout::<PreprocessPush>),
    ("deform/forward", check_layout::<DeformPush>),
    ("deform/backward", check_layout::<DeformPush>),
    ("deform/regularise", check_layout::<RegularisePush>),
    ("optim/adam", check_layout::<AdamPush>),
    ("bench/fma_peak", check_layout::<FmaPush>),
    ("bench/copy_bandwidth", check_layout::<()>),
    ("loss/ssim_prepare", check_layout::<LossPush>),
    ("densify/classify", check_layout::<ClassifyPush>),
    ("densify/expand", check_layout::<ExpandPush>),
    ("densify/gather", check_layout::<DensifyGatherPush>),
    ("densify/split", check_layout::<SplitPush>),
    ("densify/reset_opacity", check_layout::<ResetPush>),
    ("loss/blur", check_layout::<LossPush>),
    ("loss/ssim_partials", check_layout::<LossPush>),
    ("loss/photometric_grad", check_layout::<LossPush>),
    ("loss/geometry", check_layout::<LossPush>),
    ("loss/depth_grad", check_layout::<LossPush>),
    ("mesh/tsdf_mark", check_layout::<TsdfPush>),
    ("mesh/tsdf_integrate", check_layout::<TsdfPush>),
];
