//! Links the HDF5 high-level library (dimension scales, H5DS) from the same place pkg-config finds
//! libhdf5.
fn main() {
    if let Ok(out) = std::process::Command::new("pkg-config")
        .args(["--libs-only-L", "hdf5"])
        .output()
    {
        for tok in String::from_utf8_lossy(&out.stdout).split_whitespace() {
            if let Some(dir) = tok.strip_prefix("-L") {
                println!("cargo:rustc-link-search=native={dir}");
            }
        }
    }
    println!("cargo:rustc-link-lib=hdf5_hl");
    println!("cargo:rerun-if-changed=build.rs");
}
