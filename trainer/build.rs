//! Bakes an rpath to libtorch into every binary and test of the crate, so `cargo run` / `cargo
//! test` and the installed binary find libtorch without LD_LIBRARY_PATH (tch's torch-sys links
//! it dynamically but sets no rpath). `LIBTORCH` comes from .cargo/config.toml (scripts/setup).
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    match std::env::var("LIBTORCH") {
        Ok(dir) if std::path::Path::new(&dir).join("lib/libtorch_cpu.so").is_file() => {
            // Re-run (and fail with the message below) if the library disappears later.
            println!("cargo:rerun-if-changed={dir}/lib/libtorch_cpu.so");
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}/lib");
        }
        Ok(dir) => panic!("libtorch not found at {dir} (no lib/libtorch_cpu.so): run scripts/setup"),
        Err(_) => panic!("LIBTORCH is not set: run scripts/setup (it installs libtorch into .deps/ and .cargo/config.toml points at it)"),
    }
}
