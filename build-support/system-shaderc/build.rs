//! Debian's libshaderc_combined.a lacks glslang, and its libshaderc.so leaves
//! glslang symbols undefined, so the static glslang family is linked explicitly.
use std::path::Path;

const LIBS: &[&str] = &[
    "shaderc_combined",
    "glslang",
    "MachineIndependent",
    "GenericCodeGen",
    "OSDependent",
    "OGLCompiler",
    "SPIRV",
    "SPIRV-Tools-opt",
    "SPIRV-Tools",
    "glslang-default-resource-limits",
    "HLSL",
];

fn package_of(lib: &str) -> &'static str {
    match lib {
        "shaderc_combined" => "libshaderc-dev",
        l if l.starts_with("SPIRV-Tools") => "spirv-tools",
        _ => "glslang-dev",
    }
}

fn main() {
    let arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let dir = std::env::var("SHADERC_LIB_DIR")
        .unwrap_or_else(|_| format!("/usr/lib/{arch}-linux-gnu"));
    println!("cargo:rerun-if-env-changed=SHADERC_LIB_DIR");
    let missing: Vec<String> = LIBS
        .iter()
        .filter(|lib| !Path::new(&dir).join(format!("lib{lib}.a")).exists())
        .map(|lib| format!("lib{lib}.a (Debian package {})", package_of(lib)))
        .collect();
    if !missing.is_empty() {
        panic!(
            "\n\nst2dgs-vk compiles its GLSL with the system shaderc, but these static libraries \
             are missing from {dir}:\n  {}\nInstall them with:\n  apt-get install -y libshaderc-dev \
             glslang-dev spirv-tools\n(or point SHADERC_LIB_DIR at a folder holding them).\n",
            missing.join("\n  ")
        );
    }
    println!("cargo:rustc-link-search=native={dir}");
    for lib in LIBS {
        println!("cargo:rustc-link-lib=static={lib}");
    }
    println!("cargo:rustc-link-lib=dylib=stdc++");
}
