//! Where a runtime's shared library is (ONNX Runtime, OpenVINO): both are loaded at run time from
//! the Python wheel that scripts/setup.sh installs into the project's venv, so the build needs no
//! C library. The order is the same for both: the config's path, then the runtime's environment
//! variable, then the wheel in the venv. A path that is named but missing is an error rather than
//! a reason to pick another library.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// Where scripts/setup.sh puts the venv (its `$cache`).
const CACHE_ENV: &str = "FISHEYE_DEPTH_CACHE";

/// One runtime's library inside a wheel: `venv/lib/python3*/site-packages/<folder>/<prefix>*`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WheelLibrary {
    /// The folder inside site-packages (`onnxruntime/capi`, `openvino/libs`).
    pub folder: &'static str,
    /// The file name up to its version (the wheels ship only versioned names).
    pub prefix: &'static str,
}

impl WheelLibrary {
    /// The pattern an error shows for the venv's copy.
    pub fn pattern(self, cache: &Path) -> PathBuf {
        cache.join(format!(
            "venv/lib/python3*/site-packages/{}/{}*",
            self.folder, self.prefix
        ))
    }
}

/// The outcome of a search: the library, or every path (or pattern) looked at, in order.
pub(crate) type Found = Result<PathBuf, Vec<PathBuf>>;

/// Resolves a runtime library: `configured`, else the environment variable `env`, else the
/// wheel in the venv of `$FISHEYE_DEPTH_CACHE` (default `$HOME/.cache/fisheye-depth`).
pub(crate) fn resolve(configured: Option<&Path>, env: &str, wheel: WheelLibrary) -> Found {
    let non_empty = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
    let from_env = non_empty(env).map(PathBuf::from);
    let cache = non_empty(CACHE_ENV)
        .map(PathBuf::from)
        .or_else(|| non_empty("HOME").map(|home| PathBuf::from(home).join(".cache/fisheye-depth")));
    find(configured, from_env.as_deref(), cache.as_deref(), wheel)
}

/// `resolve` with the environment read by the caller (testable).
pub(crate) fn find(
    configured: Option<&Path>,
    from_env: Option<&Path>,
    cache: Option<&Path>,
    wheel: WheelLibrary,
) -> Found {
    if let Some(path) = configured.or(from_env) {
        return if path.is_file() {
            Ok(path.to_owned())
        } else {
            Err(vec![path.to_owned()])
        };
    }
    let cache = cache.map_or_else(
        || PathBuf::from("$HOME/.cache/fisheye-depth"),
        Path::to_path_buf,
    );
    venv_library(&cache.join("venv/lib"), wheel).ok_or_else(|| vec![wheel.pattern(&cache)])
}

/// The newest `python3*/site-packages/<folder>/<prefix>*` file under a venv's `lib`.
fn venv_library(lib: &Path, wheel: WheelLibrary) -> Option<PathBuf> {
    let names_in = |dir: &Path, prefix: &str| -> Vec<OsString> {
        let mut names: Vec<OsString> = std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .filter_map(Result::ok)
            .map(|entry| entry.file_name())
            .filter(|name| name.to_string_lossy().starts_with(prefix))
            .collect();
        names.sort();
        names
    };
    names_in(lib, "python3")
        .into_iter()
        .rev()
        .find_map(|python| {
            let folder = lib.join(python).join("site-packages").join(wheel.folder);
            names_in(&folder, wheel.prefix)
                .pop()
                .map(|name| folder.join(name))
                .filter(|path| path.is_file())
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    const WHEEL: WheelLibrary = WheelLibrary {
        folder: "openvino/libs",
        prefix: "libopenvino_c.so.",
    };

    #[test]
    fn a_named_library_that_is_missing_is_refused_without_falling_back() {
        let dir = tempfile::tempdir().expect("tempdir");
        let missing = dir.path().join("libopenvino_c.so.2641");
        let cache = dir.path().join("cache");
        let libs = cache.join("venv/lib/python3.11/site-packages/openvino/libs");
        std::fs::create_dir_all(&libs).expect("mkdir");
        std::fs::write(libs.join("libopenvino_c.so.2641"), b"").expect("write");
        for (configured, env) in [
            (Some(missing.as_path()), None),
            (None, Some(missing.as_path())),
        ] {
            let tried = find(configured, env, Some(&cache), WHEEL).expect_err("missing");
            assert_eq!(tried, vec![missing.clone()]);
        }
    }

    #[test]
    fn the_venv_library_is_found_by_its_versioned_name_only() {
        let dir = tempfile::tempdir().expect("tempdir");
        let tried = find(None, None, Some(dir.path()), WHEEL).expect_err("no venv");
        assert_eq!(tried, vec![WHEEL.pattern(dir.path())]);
        let libs = dir
            .path()
            .join("venv/lib/python3.11/site-packages/openvino/libs");
        std::fs::create_dir_all(&libs).expect("mkdir");
        // The plain `libopenvino.so.*` is the C++ core, not the C API.
        std::fs::write(libs.join("libopenvino.so.2641"), b"").expect("write");
        assert!(find(None, None, Some(dir.path()), WHEEL).is_err());
        std::fs::write(libs.join("libopenvino_c.so.2641"), b"").expect("write");
        let found = find(None, None, Some(dir.path()), WHEEL).expect("found");
        assert_eq!(found, libs.join("libopenvino_c.so.2641"));
    }
}
