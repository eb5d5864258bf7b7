//! The GPU layer: device choice, limits, layouts, recording and profiling.
mod common;
use st2dgs_vk::gpu::{
    kernel, reflect, reflect_spirv, split_groups, Access, BindingKind, Buffer, Context,
    ContextOptions, GpuError, Grid, Pipeline, Profile, Recorder, Specialization, KERNELS,
};
use st2dgs_vk::layouts::HOST_LAYOUTS;
use st2dgs_vk::prims::{Count, Scan, ScanConfig};

#[test]
fn a_missing_device_index_or_name_is_a_clear_error() {
    for requested in ["99", "no-such-gpu"] {
        let options = ContextOptions {
            device: Some(requested.into()),
            ..ContextOptions::default()
        };
        match Context::new(&options) {
            Err(GpuError::NoSuchDevice {
                requested: r,
                available,
            }) => {
                assert_eq!(r, requested);
                assert!(available.contains("0:"), "lists the devices: {available}");
            }
            Err(e) => panic!("wrong error for {requested}: {e}"),
            Ok(_) => panic!("device {requested} should not exist"),
        }
    }
}

#[test]
fn device_zero_by_index_and_by_name() {
    let ctx = common::context();
    let name = ctx.info().name.clone();
    for requested in ["0".to_string(), name[..4].to_lowercase()] {
        let options = ContextOptions {
            device: Some(requested),
            ..ContextOptions::default()
        };
        assert_eq!(Context::new(&options).unwrap().info().name, name);
    }
    assert!(ctx.info().missing().is_empty());
}

#[test]
fn a_buffer_past_the_device_limit_is_refused() {
    let ctx = common::context();
    let limit = ctx.info().max_storage_buffer_range;
    let too_many = (limit / 4 + 1) as usize;
    match Buffer::<u32>::new(&ctx, "huge", too_many) {
        Err(GpuError::BufferTooLarge {
            name,
            requested,
            limit: l,
            ..
        }) => {
            assert_eq!(name, "huge");
            // Sizes are padded to 16 bytes (vec4 reads).
            assert_eq!(requested, (too_many as u64 * 4).next_multiple_of(16));
            assert!(l <= limit);
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a buffer over maxStorageBufferRange was created"),
    }
    let at_limit = Buffer::<u32>::new(&ctx, "at limit", (limit / 4) as usize);
    assert!(at_limit.is_ok(), "{:?}", at_limit.err());
}

#[test]
fn oversized_uploads_are_refused() {
    let ctx = common::context();
    let buffer = Buffer::<u32>::new(&ctx, "four", 4).unwrap();
    let err = buffer.upload(&[1, 2, 3, 4, 5]).unwrap_err();
    assert!(err.to_string().contains("four"), "{err}");
}

#[test]
fn group_counts_split_into_a_2d_grid() {
    assert_eq!(split_groups(0, 65535).unwrap(), (0, 1));
    assert_eq!(split_groups(65535, 65535).unwrap(), (65535, 1));
    let (x, y) = split_groups(65536, 65535).unwrap();
    assert!(x as u64 * y as u64 >= 65536 && x <= 65535);
    assert!(matches!(
        split_groups(65535 * 65535 + 1, 65535),
        Err(GpuError::DispatchTooLarge { .. })
    ));
}

#[test]
fn every_kernel_has_a_host_layout_that_matches_its_spirv() {
    for k in KERNELS {
        let (_, check) = HOST_LAYOUTS
            .iter()
            .find(|(name, _)| *name == k.name)
            .unwrap_or_else(|| panic!("kernel {} has no entry in layouts::HOST_LAYOUTS", k.name));
        let reflected = reflect(k).unwrap();
        check(k.name, &reflected).unwrap_or_else(|e| panic!("{e}"));
    }
    assert_eq!(
        HOST_LAYOUTS.len(),
        KERNELS.len(),
        "HOST_LAYOUTS names a kernel that does not exist"
    );
}

st2dgs_vk::shader_struct! {
    /// Like ScanBlockPush but with the fields swapped.
    pub struct SwappedPush { pub use_offsets: u32, pub level: u32 }
}

#[test]
fn a_mismatched_push_struct_is_rejected_at_pipeline_creation() {
    let ctx = common::context();
    let err =
        Pipeline::<SwappedPush>::new(&ctx, "prims/scan_block", &Specialization::workgroup(64))
            .err()
            .expect("mismatch must fail");
    let text = err.to_string();
    assert!(
        text.contains("prims/scan_block") && text.contains("push constants differ"),
        "{text}"
    );
    let err = Pipeline::<()>::new(&ctx, "prims/no_such_kernel", &Specialization::workgroup(64))
        .err()
        .unwrap();
    assert!(matches!(err, GpuError::UnknownKernel(_)));
    let err = Pipeline::<()>::new(
        &ctx,
        "prims/compact_scatter",
        &Specialization::workgroup(64).with(9, 1),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string().contains("specialization constant 9"),
        "{err}"
    );
}

#[test]
fn reflection_reads_bindings_push_constants_and_spec_ids() {
    let k = kernel("prims/radix_scatter").unwrap();
    let r = reflect(k).unwrap();
    let blocks: Vec<_> = r.buffers.iter().map(|b| b.block.as_str()).collect();
    assert_eq!(
        blocks,
        [
            "KeysIn",
            "ValuesIn",
            "KeysOut",
            "ValuesOut",
            "Offsets",
            "InvocationCounts",
            "Meta",
            "Work"
        ]
    );
    assert_eq!(r.push_size, 8);
    assert_eq!(r.spec_ids, [0, 1]);
    assert!(r.buffers.iter().all(|b| b.kind == BindingKind::Storage));
    let access: Vec<_> = r.buffers.iter().map(|b| b.access).collect();
    use Access::{Read, ReadWrite, Write};
    assert_eq!(
        access,
        [Read, Read, Write, Write, Read, Read, Read, ReadWrite]
    );
    let adam = reflect(kernel("optim/adam").unwrap()).unwrap();
    assert_eq!(adam.buffers[0].access, ReadWrite, "{:?}", adam.buffers[0]);
    // The field's MLP: an array of 64 KiB uniform blocks at binding 1.
    let field = reflect(kernel("deform/forward").unwrap()).unwrap();
    assert_eq!(field.buffers[1].block, "MlpChunk");
    assert_eq!(
        field.buffers[1].kind,
        BindingKind::Uniform {
            count: 6,
            block_bytes: 65536
        }
    );
    assert_eq!(field.buffers[0].kind, BindingKind::Storage);
    assert_eq!(field.buffers[1].access, Read, "uniform blocks are read");
    assert!(reflect_spirv(&[1, 2, 3]).is_err());
    assert!(
        reflect_spirv(&[0x0723_0203, 0, 0, 0, 0, 0x7fff_0001]).is_err(),
        "truncated instruction"
    );
}

#[test]
fn profiler_scopes_nest_and_report() {
    let ctx = common::context();
    let n = 200_000;
    let scan = Scan::new(&ctx, n, ScanConfig::default()).unwrap();
    let data = Buffer::from_slice(&ctx, "data", &vec![1u32; n]).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let mut profile = Profile::default();
    for _ in 0..3 {
        rec.begin_scope("step");
        rec.begin_scope("scan");
        scan.record(&mut rec, &data, &data, Count::Host(n as u32))
            .unwrap();
        rec.end_scope();
        rec.begin_scope("fill");
        rec.fill(&data, 1);
        rec.end_scope();
        rec.end_scope();
        let times = rec.submit().unwrap();
        let names: Vec<_> = times.iter().map(|t| (t.name.as_str(), t.depth)).collect();
        assert_eq!(names, [("step", 0), ("scan", 1), ("fill", 1)]);
        assert!(times[0].ns >= times[1].ns + times[2].ns - 1.0, "{times:?}");
        assert!(times[1].ns > 0.0);
        profile.add_frame(&times);
    }
    assert_eq!(profile.frames, 3);
    assert_eq!(profile.scopes[1].samples_ns.len(), 3);
    let table = profile.table(None);
    assert!(
        table.contains("  scan") && table.contains("fill"),
        "{table}"
    );
    let json = profile.to_json();
    assert!(
        json.starts_with("{\"frames\":3,") && json.contains("\"name\":\"scan\",\"depth\":1"),
        "{json}"
    );
}

/// A kernel with five storage blocks: Flags, Positions, Packed, OutCount, Meta.
fn compact_scatter(ctx: &Context) -> Pipeline {
    Pipeline::new(ctx, "prims/compact_scatter", &Specialization::workgroup(64)).unwrap()
}

#[test]
fn wrong_bindings_are_errors_not_dispatches() {
    let ctx = common::context();
    let p = compact_scatter(&ctx);
    let b = Buffer::<u32>::new(&ctx, "b", 4).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let err = rec
        .run(&p, &[b.bind("Flags")], &(), Grid::Groups(1))
        .unwrap_err();
    assert!(
        err.to_string().contains(
            "1 buffers bound, the kernel declares 5 (Flags, Positions, Packed, OutCount, Meta)"
        ),
        "{err}"
    );
    let named = |names: [&'static str; 5]| names.map(|n| b.bind(n));
    let err = rec
        .run(
            &p,
            &named(["Flags", "Positions", "Flags", "OutCount", "Meta"]),
            &(),
            Grid::Groups(1),
        )
        .unwrap_err();
    assert!(
        err.to_string()
            .contains("binding 2 is block Packed, the pass bound Flags there"),
        "{err}"
    );
    let err = rec
        .run(
            &p,
            &named(["Flags", "Positions", "Packed", "OutCount", "Meta"]),
            &(),
            Grid::Indirect(&b, 2),
        )
        .unwrap_err();
    assert!(err.to_string().contains("indirect"), "{err}");
    rec.submit().unwrap();
}

/// A barrier goes before a command that reads what an earlier one wrote or
/// writes what an earlier one touched since the last barrier, and nowhere else.
#[test]
fn barriers_follow_the_declared_accesses() {
    let ctx = common::context();
    // Flags, Positions and Meta are readonly; Packed and OutCount writeonly.
    let p = compact_scatter(&ctx);
    let buffers: Vec<_> = (0..7)
        .map(|i| Buffer::<u32>::new(&ctx, &format!("b{i}"), 4).unwrap())
        .collect();
    let [a, b, c, d, e, f, g] = [0, 1, 2, 3, 4, 5, 6].map(|i| &buffers[i]);
    let scatter = |rec: &mut Recorder, packed: &Buffer<u32>, count: &Buffer<u32>| {
        let bindings = [
            a.bind("Flags"),
            b.bind("Positions"),
            packed.bind("Packed"),
            count.bind("OutCount"),
            e.bind("Meta"),
        ];
        // No workgroups: nothing runs, the accesses still count.
        rec.run(&p, &bindings, &(), Grid::Groups(0)).unwrap();
    };
    let mut rec = Recorder::new(&ctx).unwrap();
    rec.fill(a, 0);
    rec.fill(b, 0);
    assert_eq!(rec.barriers(), 0, "two writes to different buffers");
    scatter(&mut rec, c, d);
    assert_eq!(rec.barriers(), 1, "reads after writes");
    scatter(&mut rec, c, d);
    assert_eq!(rec.barriers(), 2, "writes after writes");
    scatter(&mut rec, f, g);
    assert_eq!(
        rec.barriers(),
        2,
        "reads after reads, writes to untouched buffers"
    );
    rec.fill(a, 1);
    assert_eq!(rec.barriers(), 3, "a write after reads");
    rec.copy(c, f, 4);
    assert_eq!(rec.barriers(), 3, "a copy between buffers untouched since");
    rec.copy(a, g, 4);
    assert_eq!(rec.barriers(), 4, "a copy from a buffer written before");
    rec.submit().unwrap();
    assert_eq!(rec.barriers(), 5, "the writes are made visible to the host");
    assert_eq!(a.download().unwrap(), [1; 4]);
}

#[test]
fn mesa_releases_older_than_24_are_warned_about() {
    let mut info = common::context().info().clone();
    for (driver, version, warned) in [
        ("llvmpipe Mesa 22.3.6 (LLVM 15.0.6)", Some((22, 3)), true),
        (
            "llvmpipe Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)",
            Some((25, 0)),
            false,
        ),
        ("RADV Mesa 24.2.8-1ubuntu1~24.04.1", Some((24, 2)), false),
        ("NVIDIA 550.54.14", None, false),
    ] {
        info.driver = driver.into();
        assert_eq!(info.mesa_version(), version, "{driver}");
        assert_eq!(info.driver_warning().is_some(), warned, "{driver}");
    }
}

/// Counting kernels tally into their own dispatch's slot and scopes sum
/// their dispatches; with counting off no scope has work. A one-block scan
/// reads and writes each element once (8 bytes) and does no float work;
/// a two-level one also reads every element in its reduce pass (4 more)
/// and scans its block sums (8 each).
#[test]
fn work_counters_sum_each_scopes_dispatches() {
    let ctx = common::context();
    let config = ScanConfig::default();
    let block = (config.workgroup_size * config.items_per_invocation) as usize;
    let mut rec = Recorder::new(&ctx).unwrap();
    let run = |rec: &mut Recorder, n: usize| {
        let scan = Scan::new(&ctx, n, config).unwrap();
        let data = Buffer::from_slice(&ctx, "data", &vec![1u32; n]).unwrap();
        rec.begin_scope("outer");
        rec.begin_scope("scan");
        scan.record(rec, &data, &data, Count::Host(n as u32))
            .unwrap();
        rec.end_scope();
        rec.end_scope();
        let times = rec.submit().unwrap();
        assert_eq!(data.download().unwrap()[n - 1], n as u32 - 1);
        times
    };
    let bytes = |times: &[st2dgs_vk::gpu::ScopeTime], name: &str| {
        let t = times.iter().find(|t| t.name == name).unwrap();
        t.work.map(|w| (w.flops, w.bytes))
    };
    ctx.count_work(true);
    rec.submit().unwrap(); // counting starts with the next frame
    let one = run(&mut rec, 1000);
    assert_eq!(bytes(&one, "scan"), Some((0.0, 8000.0)));
    assert_eq!(bytes(&one, "outer"), bytes(&one, "scan"));
    let n = 3 * block + 5;
    let two = run(&mut rec, n);
    let blocks = n.div_ceil(block) as f64;
    assert_eq!(
        bytes(&two, "scan"),
        Some((0.0, 12.0 * n as f64 + 8.0 * blocks))
    );
    ctx.count_work(false);
    rec.submit().unwrap();
    let off = run(&mut rec, 1000);
    assert_eq!(bytes(&off, "scan"), None);
}
