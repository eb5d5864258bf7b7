//! GPU scan, radix sort and compaction against the CPU reference (lavapipe).
mod common;
use st2dgs_vk::gpu::{Buffer, Context, Recorder};
use st2dgs_vk::prims::cpu;
use st2dgs_vk::prims::{Compact, Count, RadixSort, Scan, ScanConfig, SortConfig};
use st2dgs_vk::rng::Pcg32;

const SIZES: &[usize] = &[0, 1, 7, 255, 256, 257, 100_000, (1 << 20) + 3];

/// Small blocks so that a size the 128 MiB buffer range allows needs more than
/// 65535 workgroups (a 2D grid).
fn tiny_blocks() -> ScanConfig {
    ScanConfig {
        workgroup_size: 64,
        items_per_invocation: 1,
    }
}
const MANY_GROUPS: usize = 64 * 65_536 + 5;

fn gpu_scan(ctx: &Context, input: &[u32], config: ScanConfig) -> Vec<u32> {
    let scan = Scan::new(ctx, input.len(), config).unwrap();
    let data = Buffer::from_slice(ctx, "input", input).unwrap();
    let out = Buffer::<u32>::new(ctx, "output", input.len()).unwrap();
    out.upload(&vec![0xdead_beef; input.len()]).unwrap(); // poison
    let mut rec = Recorder::new(ctx).unwrap();
    scan.record(&mut rec, &data, &out, Count::Host(input.len() as u32))
        .unwrap();
    rec.submit().unwrap();
    out.download().unwrap()
}

/// Both of the sort's block shapes: the CPU driver's long runs and a GPU's
/// short ones, each tested here.
fn sort_configs(ctx: &Context) -> [SortConfig; 2] {
    let long = SortConfig::for_device(ctx.info());
    assert_eq!(
        long.items_per_invocation, 2048,
        "lavapipe gets the CPU shape"
    );
    [
        long,
        SortConfig {
            items_per_invocation: 64,
            ..long
        },
    ]
}

fn gpu_sort(
    ctx: &Context,
    keys: &[u32],
    values: &[u32],
    bits: u32,
    config: SortConfig,
) -> (Vec<u32>, Vec<u32>) {
    let sort = RadixSort::new(ctx, keys.len(), config).unwrap();
    let k = Buffer::from_slice(ctx, "keys", keys).unwrap();
    let v = Buffer::from_slice(ctx, "values", values).unwrap();
    let mut rec = Recorder::new(ctx).unwrap();
    sort.record(&mut rec, &k, &v, Count::Host(keys.len() as u32), bits)
        .unwrap();
    rec.submit().unwrap();
    (k.download().unwrap(), v.download().unwrap())
}

#[test]
fn scan_matches_cpu_for_every_size() {
    let ctx = common::context();
    let mut rng = Pcg32::new(1);
    for &n in SIZES {
        let input: Vec<u32> = (0..n).map(|_| rng.below(1 << 12)).collect();
        assert_eq!(
            gpu_scan(&ctx, &input, ScanConfig::default()),
            cpu::exclusive_scan(&input),
            "n = {n}"
        );
    }
}

#[test]
fn scan_in_place_and_with_wrapping_sums() {
    let ctx = common::context();
    let mut rng = Pcg32::new(2);
    let input = rng.fill_u32(50_000); // sums wrap around u32, as on the CPU
    let scan = Scan::new(&ctx, input.len(), ScanConfig::default()).unwrap();
    let data = Buffer::from_slice(&ctx, "data", &input).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    scan.record(&mut rec, &data, &data, Count::Host(input.len() as u32))
        .unwrap();
    rec.submit().unwrap();
    assert_eq!(data.download().unwrap(), cpu::exclusive_scan(&input));
}

#[test]
fn scan_over_more_than_65535_workgroups() {
    let ctx = common::context();
    let input: Vec<u32> = (0..MANY_GROUPS as u32).map(|i| i % 3).collect();
    assert_eq!(
        gpu_scan(&ctx, &input, tiny_blocks()),
        cpu::exclusive_scan(&input)
    );
}

#[test]
fn scan_reads_its_count_from_a_gpu_buffer() {
    let ctx = common::context();
    let input: Vec<u32> = (0..10_000).map(|i| i % 5).collect();
    let scan = Scan::new(&ctx, input.len(), ScanConfig::default()).unwrap();
    let data = Buffer::from_slice(&ctx, "input", &input).unwrap();
    let out = Buffer::from_slice(&ctx, "output", &vec![7u32; input.len()]).unwrap();
    let count = Buffer::from_slice(&ctx, "count", &[0, 6_000]).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    scan.record(&mut rec, &data, &out, Count::Gpu(&count, 1))
        .unwrap();
    rec.submit().unwrap();
    let got = out.download().unwrap();
    assert_eq!(got[..6_000], cpu::exclusive_scan(&input[..6_000]));
    assert!(
        got[6_000..].iter().all(|&x| x == 7),
        "elements past the count are untouched"
    );
}

#[test]
fn sort_matches_cpu_for_every_size() {
    let ctx = common::context();
    let mut rng = Pcg32::new(3);
    for &n in SIZES {
        let keys = rng.fill_u32(n);
        let values: Vec<u32> = (0..n as u32).collect();
        for config in sort_configs(&ctx) {
            let got = gpu_sort(&ctx, &keys, &values, 32, config);
            assert_eq!(
                got,
                cpu::sort_pairs(&keys, &values, 32),
                "n = {n}, {config:?}"
            );
        }
    }
}

#[test]
fn sort_is_stable_and_sorts_only_the_requested_bits() {
    let ctx = common::context();
    let mut rng = Pcg32::new(4);
    let n = 100_003;
    let values: Vec<u32> = (0..n as u32).collect();
    for bits in [1, 13, 32] {
        // Few distinct digits, so stability matters; high bits must not be sorted by.
        let keys: Vec<u32> = (0..n)
            .map(|_| rng.below(37) | (rng.below(4) << 30))
            .collect();
        for config in sort_configs(&ctx) {
            let got = gpu_sort(&ctx, &keys, &values, bits, config);
            assert_eq!(
                got,
                cpu::sort_pairs(&keys, &values, bits),
                "bits = {bits}, {config:?}"
            );
        }
    }
    let equal = vec![0xabcd_1234u32; n];
    for config in sort_configs(&ctx) {
        let (k, v) = gpu_sort(&ctx, &equal, &values, 32, config);
        assert_eq!(k, equal);
        assert_eq!(v, values, "equal keys keep their order");
    }
}

/// The smallest blocks (16 x 4 elements, thousands of workgroups, each run
/// shorter than a digit's bucket). More than 65535 sort workgroups would need
/// per-invocation counts past the 128 MiB buffer range (256 u32 an
/// invocation), so the 2D grid is the scan's test.
#[test]
fn sort_with_the_smallest_blocks_matches_cpu() {
    let ctx = common::context();
    let mut rng = Pcg32::new(5);
    let n = 200_003;
    let keys = rng.fill_u32(n);
    let values: Vec<u32> = (0..n as u32).collect();
    let config = SortConfig {
        workgroup_size: 16,
        items_per_invocation: 4,
        scan: ScanConfig::default(),
    };
    assert_eq!(
        gpu_sort(&ctx, &keys, &values, 32, config),
        cpu::sort_pairs(&keys, &values, 32)
    );
}

#[test]
fn sort_refuses_blocks_it_cannot_run() {
    let ctx = common::context();
    for (workgroup_size, items_per_invocation) in [(17, 4), (16, 6), (16, 0), (0, 4)] {
        let config = SortConfig {
            workgroup_size,
            items_per_invocation,
            scan: ScanConfig::default(),
        };
        let err = RadixSort::new(&ctx, 1000, config).err().expect("refused");
        assert!(err.to_string().contains("prims/radix_scatter"), "{err}");
    }
}

#[test]
fn sort_reads_its_count_from_a_gpu_buffer_and_clamps_it() {
    let ctx = common::context();
    let mut rng = Pcg32::new(6);
    let keys = rng.fill_u32(5_000);
    let values: Vec<u32> = (0..5_000).collect();
    let sort = RadixSort::new(&ctx, 5_000, SortConfig::for_device(ctx.info())).unwrap();
    for (count, sorted) in [(3_000u32, 3_000usize), (u32::MAX, 5_000)] {
        let k = Buffer::from_slice(&ctx, "keys", &keys).unwrap();
        let v = Buffer::from_slice(&ctx, "values", &values).unwrap();
        let count_buffer = Buffer::from_slice(&ctx, "count", &[count]).unwrap();
        let mut rec = Recorder::new(&ctx).unwrap();
        sort.record(&mut rec, &k, &v, Count::Gpu(&count_buffer, 0), 32)
            .unwrap();
        rec.submit().unwrap();
        let (ek, ev) = cpu::sort_pairs(&keys[..sorted], &values[..sorted], 32);
        let (gk, gv) = (k.download().unwrap(), v.download().unwrap());
        assert_eq!(
            (&gk[..sorted], &gv[..sorted]),
            (&ek[..], &ev[..]),
            "count {count}"
        );
        assert_eq!(&gk[sorted..], &keys[sorted..]);
    }
}

#[test]
fn compaction_matches_cpu() {
    let ctx = common::context();
    let mut rng = Pcg32::new(7);
    for n in [0usize, 1, 257, 100_000] {
        let flags: Vec<u32> = (0..n).map(|_| (rng.below(4) == 0) as u32).collect();
        let compact = Compact::new(&ctx, n).unwrap();
        let f = Buffer::from_slice(&ctx, "flags", &flags).unwrap();
        let packed = Buffer::from_slice(&ctx, "packed", &vec![u32::MAX; n]).unwrap();
        let kept = Buffer::from_slice(&ctx, "kept", &[12345u32]).unwrap();
        let mut rec = Recorder::new(&ctx).unwrap();
        compact
            .record(&mut rec, &f, &packed, &kept, Count::Host(n as u32))
            .unwrap();
        rec.submit().unwrap();
        let expected = cpu::compact(&flags);
        let kept = kept.download().unwrap()[0] as usize;
        assert_eq!(kept, expected.len(), "n = {n}");
        assert_eq!(packed.download_prefix(kept).unwrap(), expected, "n = {n}");
    }
}

#[test]
fn host_counts_past_capacity_are_errors() {
    let ctx = common::context();
    let scan = Scan::new(&ctx, 100, ScanConfig::default()).unwrap();
    let data = Buffer::<u32>::new(&ctx, "data", 100).unwrap();
    let mut rec = Recorder::new(&ctx).unwrap();
    let err = scan
        .record(&mut rec, &data, &data, Count::Host(101))
        .unwrap_err();
    assert!(err.to_string().contains("exceed the capacity"), "{err}");
    let small = Buffer::<u32>::new(&ctx, "small", 50).unwrap();
    let err = scan
        .record(&mut rec, &small, &data, Count::Host(10))
        .unwrap_err();
    assert!(err.to_string().contains("small"), "{err}");
}
