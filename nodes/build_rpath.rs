//! Shared build script of every package that links MuJoCo into a binary or a test.
//!
//! mujoco-rs links `libmujoco.so` from `MUJOCO_DYNAMIC_LINK_DIR` (set, relative to the
//! workspace, in `.cargo/config.toml`). Baking the same folder into the rpath lets the
//! binaries, tests and benches start without anyone setting `LD_LIBRARY_PATH`.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
