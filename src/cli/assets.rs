//! Where the shipped files (params/, lua/) are found: as given, else beside the crate that
//! built this binary, so `nfft demo` works from any directory on the machine that built it.

use std::path::{Path, PathBuf};

pub fn resolve(path: &Path) -> PathBuf {
    if path.exists() || path.is_absolute() {
        return path.to_path_buf();
    }
    let beside_crate = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    if beside_crate.exists() {
        beside_crate
    } else {
        path.to_path_buf()
    }
}
