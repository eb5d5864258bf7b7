//! PLY reading and writing (surfels, point clouds, meshes): round trips and
//! clear errors.
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::{ply, ColorModel, RandomSurfels, Surfels};
use std::path::{Path, PathBuf};

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("st2dgs-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn scene(n: usize) -> Surfels {
    Surfels::random(&mut Pcg32::new(3), n, &RandomSurfels::default())
}

fn error_of(bytes: &[u8]) -> String {
    let path = Path::new("test.ply");
    match ply::read_from(&mut std::io::Cursor::new(bytes), path) {
        Ok(_) => panic!("accepted a bad file"),
        Err(e) => e.to_string(),
    }
}

fn header(props: &[&str], count: usize, format: &str) -> String {
    let mut h = format!("ply\nformat {format} 1.0\nelement vertex {count}\n");
    for p in props {
        h += &format!("property float {p}\n");
    }
    h + "end_header\n"
}

const BASIC: &[&str] = &[
    "x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "rot_0", "rot_1",
    "rot_2", "rot_3",
];

#[test]
fn write_then_read_gives_the_same_surfels() {
    let s = scene(57);
    let path = temp("roundtrip.ply");
    ply::write(&path, &s).unwrap();
    let back = ply::read(&path).unwrap();
    assert_eq!(back, s);
    // The layout existing viewers expect: 61 float properties per vertex.
    let bytes = std::fs::read(&path).unwrap();
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let text = String::from_utf8_lossy(&bytes[..end]);
    assert!(text.contains("property float f_rest_44\nproperty float opacity\nproperty float scale_0\nproperty float scale_1\nproperty float rot_0"));
    assert_eq!(bytes.len() - end, 57 * 61 * 4);
}

#[test]
fn f_rest_is_channel_major() {
    let mut s = Surfels::empty(ColorModel::Sh);
    let sh: Vec<f32> = (0..48).map(|i| i as f32).collect();
    s.push([0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 2], 0.0, &sh);
    let path = temp("order.ply");
    ply::write(&path, &s).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let start = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let f: Vec<f32> = bytes[start..]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    // f_dc_c = coefficient 0 of channel c; f_rest_{15 c + k - 1} = coefficient k, channel c.
    assert_eq!(&f[6..9], &[0.0, 1.0, 2.0]);
    assert_eq!(f[9], 3.0); // f_rest_0: coefficient 1, red
    assert_eq!(f[9 + 15], 4.0); // f_rest_15: coefficient 1, green
    assert_eq!(f[9 + 14], 45.0); // f_rest_14: coefficient 15, red
}

#[test]
fn reads_ascii_low_degree_files_with_extra_properties() {
    let mut props = BASIC.to_vec();
    props.insert(3, "confidence"); // an extra property: ignored
    let mut text = header(&props, 2, "ascii");
    text += "1 2 3 9 0.1 0.2 0.3 -1 -2 -3 1 0 0 0\n";
    text += "4 5 6 9 0.4 0.5 0.6 1 2 3 0 1 0 0\n";
    let s = ply::read_from(
        &mut std::io::Cursor::new(text.as_bytes()),
        Path::new("a.ply"),
    )
    .unwrap();
    assert_eq!(s.len(), 2);
    assert_eq!(&s.means[3..6], &[4.0, 5.0, 6.0]);
    assert_eq!(&s.colors[0..3], &[0.1, 0.2, 0.3]);
    assert!(s.colors[3..48].iter().all(|&v| v == 0.0));
    assert_eq!(s.opacity_logits, vec![-1.0, 1.0]);
    assert_eq!(&s.quats[4..8], &[0.0, 1.0, 0.0, 0.0]);
}

#[test]
fn malformed_files_are_errors_that_name_the_problem() {
    let no_opacity: Vec<&str> = BASIC.iter().copied().filter(|p| *p != "opacity").collect();
    let e = error_of(header(&no_opacity, 0, "binary_little_endian").as_bytes());
    assert!(
        e.contains("test.ply") && e.contains("opacity is missing"),
        "{e}"
    );

    let mut bytes = header(BASIC, 3, "binary_little_endian").into_bytes();
    bytes.extend(std::iter::repeat_n(0u8, 4 * BASIC.len() * 2 + 7));
    let e = error_of(&bytes);
    assert!(
        e.contains("element vertex declares 3 rows, more than the 111 bytes"),
        "{e}"
    );

    let mut rest = BASIC.to_vec();
    let names: Vec<String> = (0..10).map(|i| format!("f_rest_{i}")).collect();
    rest.extend(names.iter().map(|s| s.as_str()));
    let e = error_of(header(&rest, 0, "binary_little_endian").as_bytes());
    assert!(e.contains("10 f_rest"), "{e}");

    let mut text = header(BASIC, 1, "ascii");
    text += "1 2 3 0.1 0.2 0.3 -1 -2 -3 1 0 0\n";
    let e = error_of(text.as_bytes());
    assert!(
        e.contains("row 0 has 12 values, the header declares 13"),
        "{e}"
    );
    let mut text = header(BASIC, 1, "ascii");
    text += "1 2 nan 0.1 0.2 0.3 -1 -2 -3 1 0 0 0\n";
    let e = error_of(text.as_bytes());
    assert!(e.contains("surfel 0") && e.contains("not finite"), "{e}");
    let mut text = header(BASIC, 2, "ascii");
    text += "1 2 3 0.1 0.2 0.3 -1 -2 -3 1 0 0 0\n1 2 3 0.1 0.2 0.3 -1 -2 -3 0 0 0 0\n";
    let e = error_of(text.as_bytes());
    assert!(e.contains("surfel 1 has the rotation (0, 0, 0, 0)"), "{e}");
    let mut gaussians = BASIC.to_vec();
    gaussians.push("scale_2");
    let e = error_of(header(&gaussians, 0, "binary_little_endian").as_bytes());
    assert!(
        e.contains("scale_2") && e.contains("3D Gaussian splatting"),
        "{e}"
    );

    assert!(error_of(b"PLY\n").contains("not a PLY file"));
    // Random bytes: not text at all.
    let noise: Vec<u8> = (0..4000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    assert!(error_of(&noise).contains("not a PLY file"));
    let mut bytes = b"ply\nformat ascii 1.0\ncomment ".to_vec();
    bytes.extend([0xffu8, 0xfe, b'\n']);
    assert!(error_of(&bytes).contains("header line 3 is not text"));
    assert!(error_of(b"ply\nformat ascii 1.0\nelement vertex x\n").contains("bad count"));
    assert!(error_of(b"ply\nformat ascii 1.0\nelement vertex 1\n").contains("no end_header"));
    let e = error_of(b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n");
    assert!(e.contains("no vertex element"), "{e}");
    let e = error_of(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n");
    assert!(e.contains("list property"), "{e}");
    let e = ply::read(Path::new("/nonexistent/splats.ply"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/splats.ply"), "{e}");
}

/// Counts a header declares are checked against the bytes after it before
/// anything is allocated from them (a 2^32-1 count aborted on a 2 TB
/// allocation, 2^64-1 panicked on capacity overflow).
#[test]
fn huge_declared_counts_are_errors_not_allocations() {
    for count in ["4294967295", "18446744073709551615"] {
        for format in ["binary_little_endian", "ascii"] {
            let mut bytes = header(BASIC, 0, format)
                .replace("element vertex 0", &format!("element vertex {count}"))
                .into_bytes();
            bytes.extend([0u8; 64]);
            let e = error_of(&bytes);
            assert!(
                e.contains("test.ply")
                    && e.contains(&format!("element vertex declares {count} rows"))
                    && e.contains("64 bytes after the header"),
                "{e}"
            );
            let path = temp(&format!("huge-{count}-{format}.ply"));
            std::fs::write(&path, &bytes).unwrap();
            let e = ply::read_mesh(&path).unwrap_err().to_string();
            assert!(
                e.contains(&path.display().to_string()) && e.contains("declares"),
                "{e}"
            );
        }
    }
    // A face list: each row takes at least its count.
    let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nelement face 1000000000\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    bytes.extend([3u8, 0, 0, 0, 0]);
    let path = temp("huge-faces.ply");
    std::fs::write(&path, &bytes).unwrap();
    let e = ply::read_mesh(&path).unwrap_err().to_string();
    assert!(e.contains("element face declares 1000000000 rows"), "{e}");
    // Rows without properties would take no bytes at all.
    let e = error_of(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 18446744073709551615\nend_header\n",
    );
    assert!(
        e.contains("has 18446744073709551615 rows but no properties"),
        "{e}"
    );
}

#[test]
fn points_and_meshes_written_read_back() {
    let positions = [[0.5, -1.0, 2.0], [3.0, 0.25, -0.5], [1.0, 1.0, 1.0]];
    let colours = [[255u8, 0, 10], [1, 128, 254], [7, 7, 7]];
    let normals = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let coloured = temp("points.ply");
    let vertices = ply::Vertices {
        positions: &positions,
        normals: None,
        colours: Some(&colours),
    };
    ply::write_points(&coloured, &vertices).unwrap();
    let read = ply::read_points(&coloured).unwrap();
    for ((p, c), r) in positions.iter().zip(&colours).zip(&read) {
        assert_eq!(&r[..3], p);
        let bytes: Vec<u8> = r[3..].iter().map(|v| (v * 255.0).round() as u8).collect();
        assert_eq!(&bytes, c);
    }
    // Normals without colours: the points read grey.
    let plain = temp("normals.ply");
    let with_normals = ply::Vertices {
        normals: Some(&normals),
        colours: None,
        ..vertices
    };
    ply::write_points(&plain, &with_normals).unwrap();
    assert!(ply::read_points(&plain)
        .unwrap()
        .iter()
        .all(|r| r[3..] == [0.5; 3]));
    let mesh = temp("triangle.ply");
    let full = ply::Vertices {
        colours: Some(&colours),
        ..with_normals
    };
    ply::write_mesh(&mesh, &full, &[[0, 1, 2]]).unwrap();
    let (read, triangles) = ply::read_mesh(&mesh).unwrap();
    assert_eq!(read, positions);
    assert_eq!(triangles, [[0, 1, 2]]);
}
