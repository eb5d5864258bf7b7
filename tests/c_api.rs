//! The C ABI: include/st2dgs.h declares exactly the functions src/capi.rs
//! exports (same names and parameter counts, same status codes), and
//! examples/c_api.c, compiled with the system C compiler against the cdylib,
//! trains, renders, meshes and checks the error paths.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// name -> parameter count, for `st2dgs_*(...)` declarations found by `find`.
fn signatures(text: &str, find: &str) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    let mut rest = text;
    while let Some(at) = rest.find(find) {
        let after = &rest[at + find.len()..];
        let name: String = after
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        let args_start = after.find('(').unwrap();
        let mut depth = 0;
        let mut end = args_start;
        for (i, c) in after[args_start..].char_indices() {
            match c {
                '(' => depth += 1,
                ')' => {
                    depth -= 1;
                    if depth == 0 {
                        end = args_start + i;
                        break;
                    }
                }
                _ => {}
            }
        }
        let args = after[args_start + 1..end].trim();
        let count = if args.is_empty() || args == "void" {
            0
        } else {
            // Commas inside nested parentheses (function pointers) do not count.
            let mut depth = 0;
            let mut commas = 0;
            for c in args.chars() {
                match c {
                    '(' | '<' => depth += 1,
                    ')' | '>' => depth -= 1,
                    ',' if depth == 0 => commas += 1,
                    _ => {}
                }
            }
            commas + 1 - args.trim_end().ends_with(',') as usize
        };
        out.insert(format!("st2dgs_{name}"), count);
        rest = &after[end..];
    }
    out
}

#[test]
fn header_matches_the_rust_exports() {
    let header = std::fs::read_to_string(root().join("include/st2dgs.h")).unwrap();
    let rust = std::fs::read_to_string(root().join("src/capi.rs")).unwrap();
    // C declarations: a return type, then the name, at the start of a line.
    let decls: String = header
        .lines()
        .filter(|l| {
            l.starts_with("int st2dgs_")
                || l.starts_with("void st2dgs_")
                || l.starts_with("const char *st2dgs_")
        })
        .map(|l| l.to_string())
        .collect::<Vec<_>>()
        .join("\n");
    // Join continuation lines of declarations split over several lines.
    let mut joined = String::new();
    let mut pending = String::new();
    for line in header.lines() {
        if !pending.is_empty() {
            pending.push_str(line.trim());
            if line.contains(");") {
                joined.push_str(&pending);
                joined.push('\n');
                pending.clear();
            }
            continue;
        }
        if decls.contains(line) && line.contains("st2dgs_") {
            if line.contains(");") {
                joined.push_str(line);
                joined.push('\n');
            } else {
                pending = line.to_string();
            }
        }
    }
    let c = signatures(&joined, " st2dgs_")
        .into_iter()
        .chain(signatures(&joined, "*st2dgs_"))
        .collect::<BTreeMap<_, _>>();
    let r = signatures(&rust, "extern \"C\" fn st2dgs_");
    assert!(!r.is_empty());
    assert_eq!(c, r, "include/st2dgs.h and src/capi.rs disagree");
    for (name, value) in [
        ("ST2DGS_OK", st2dgs_vk::capi::ST2DGS_OK),
        (
            "ST2DGS_INVALID_ARGUMENT",
            st2dgs_vk::capi::ST2DGS_INVALID_ARGUMENT,
        ),
        ("ST2DGS_IO", st2dgs_vk::capi::ST2DGS_IO),
        ("ST2DGS_DEVICE", st2dgs_vk::capi::ST2DGS_DEVICE),
        ("ST2DGS_CANCELLED", st2dgs_vk::capi::ST2DGS_CANCELLED),
        ("ST2DGS_INTERNAL", st2dgs_vk::capi::ST2DGS_INTERNAL),
        ("ST2DGS_CONFIG", st2dgs_vk::capi::ST2DGS_CONFIG),
        ("ST2DGS_DATA", st2dgs_vk::capi::ST2DGS_DATA),
    ] {
        assert!(
            header.contains(&format!("{name} = {value}")),
            "{name} is not {value} in the header"
        );
    }
    // Struct layouts the header spells out.
    assert_eq!(
        std::mem::size_of::<st2dgs_vk::capi::St2dgsCamera>(),
        8 + 4 * 8 + 16 * 8
    );
    assert_eq!(
        std::mem::size_of::<st2dgs_vk::capi::St2dgsProgress>(),
        5 * 8
    );
}

/// The folder holding the cdylib next to this test's binary (target/<profile>).
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

#[test]
fn c_example_trains_renders_and_meshes() {
    let lib = library_dir();
    assert!(
        lib.join("libst2dgs_vk.so").exists(),
        "no cdylib in {}",
        lib.display()
    );
    let scratch = std::env::temp_dir().join(format!("st2dgs-capi-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let exe = scratch.join("c_api");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = Command::new(&cc)
        .args(["-std=c11", "-pthread", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(root().join("include"))
        .arg(root().join("examples/c_api.c"))
        .arg("-L")
        .arg(&lib)
        .arg("-lst2dgs_vk")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-o")
        .arg(&exe)
        .status()
        .unwrap_or_else(|e| panic!("running {cc}: {e}"));
    assert!(status.success(), "compiling examples/c_api.c failed");
    let out = Command::new(&exe)
        .arg(&scratch)
        .env("ST2DGS_VALIDATION", "1")
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    println!("{text}");
    assert!(out.status.success() && text.contains("c_api: ok"), "{text}");
    assert!(Path::new(&scratch.join("model.bin")).exists());
    assert!(st2dgs_vk::splat::ply::read(&scratch.join("frame.ply")).is_ok());
}
