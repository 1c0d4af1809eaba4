//! Puts `memory.x` where the linker finds it. With `SUTUREFORMER_CORTEX_M_BENCH` set to a
//! bundle folder, also copies its `weights.safetensors`, `model.json` and (when it has
//! one: a kinematic-guided bundle) `kinematic.safetensors` into `OUT_DIR` (an empty
//! `kinematic.safetensors` stands for none) and turns on `cfg(bench_bundle)`: the harness
//! then times that bundle too.

use std::path::{Path, PathBuf};
use std::{env, fs};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x to OUT_DIR");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo::rustc-check-cfg=cfg(bench_bundle)");
    println!("cargo:rerun-if-env-changed=SUTUREFORMER_CORTEX_M_BENCH");
    if let Some(dir) = env::var_os("SUTUREFORMER_CORTEX_M_BENCH") {
        let bench = out.join("bench");
        fs::create_dir_all(&bench).expect("create OUT_DIR/bench");
        for file in ["weights.safetensors", "model.json"] {
            let from = Path::new(&dir).join(file);
            fs::copy(&from, bench.join(file))
                .unwrap_or_else(|e| panic!("copy {}: {e}", from.display()));
            println!("cargo:rerun-if-changed={}", from.display());
        }
        let kinematic = Path::new(&dir).join("kinematic.safetensors");
        let bytes = if kinematic.exists() {
            fs::read(&kinematic).unwrap_or_else(|e| panic!("read {}: {e}", kinematic.display()))
        } else {
            Vec::new()
        };
        fs::write(bench.join("kinematic.safetensors"), bytes)
            .expect("write OUT_DIR/bench/kinematic.safetensors");
        println!("cargo:rerun-if-changed={}", kinematic.display());
        println!("cargo:rustc-cfg=bench_bundle");
    }
}
