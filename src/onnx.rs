//! ONNX Runtime, loaded once per process and shared by every model the server runs (the RLNM, the
//! NaviSTAR model, CADRL, SRNN), and where the files it needs are found. `ort` is built with
//! `load-dynamic`: the library is found at run time, from a setting, `ORT_DYLIB_PATH`, or where
//! `scripts/ort-lib` installs it, and a missing or wrong library is an error that names the fix,
//! never a panic. Relative model paths (the defaults are `models/...`) are found from the working
//! directory, else from the checkout `salm` was built in or the folders above the binary, so `salm`
//! works when run from anywhere.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The environment variable naming the ONNX Runtime shared library.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// Where `scripts/ort-lib` installs the ONNX Runtime wheel, relative to the repository.
const ORT_VENV: &str = "target/ort-venv";

const FIX_LIBRARY: &str = "run scripts/ort-lib in the repository (it installs the onnxruntime==1.31.1 wheel \
     into target/ort-venv, where salm finds it) or point ORT_DYLIB_PATH (or --ort-library, the \
     `ort_library` setting) at a libonnxruntime.so.1.31.1";

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RuntimeError {
    #[error("no ONNX Runtime library configured: {FIX_LIBRARY}")]
    NoLibrary,
    #[error("cannot load the ONNX Runtime library {path}: {reason}; {FIX_LIBRARY}")]
    Library { path: PathBuf, reason: String },
}

/// The loaded runtime: one environment per process (ort's rule). Only a success is kept, so a wrong
/// path can be corrected by the next call.
static RUNTIME: Mutex<Option<&'static ort::environment::Environment>> = Mutex::new(None);

/// Where to find the ONNX Runtime library: the setting, else `ORT_DYLIB_PATH`, else the wheel
/// `scripts/ort-lib` installed under the working directory or one of the `search_roots`.
pub fn library_path(setting: Option<&Path>) -> Result<PathBuf, RuntimeError> {
    if let Some(p) = setting {
        return Ok(p.to_path_buf());
    }
    match std::env::var_os(ORT_DYLIB_ENV) {
        Some(p) if !p.is_empty() => Ok(PathBuf::from(p)),
        // The working directory first (salm run from a checkout), then the search roots.
        _ => std::iter::once(PathBuf::from("."))
            .chain(search_roots())
            .find_map(|root| venv_library(&root))
            .ok_or(RuntimeError::NoLibrary),
    }
}

/// The library of the wheel in `root`'s `target/ort-venv`
/// (`lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.*`), if one is installed.
pub fn venv_library(root: &Path) -> Option<PathBuf> {
    let entries = |dir: PathBuf| -> Vec<PathBuf> {
        let mut paths: Vec<PathBuf> =
            std::fs::read_dir(dir).into_iter().flatten().flatten().map(|e| e.path()).collect();
        paths.sort();
        paths
    };
    let named =
        |p: &Path, prefix: &str| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with(prefix));
    entries(root.join(ORT_VENV).join("lib")).into_iter().filter(|p| named(p, "python3")).find_map(|python| {
        let capi = python.join("site-packages/onnxruntime/capi");
        entries(capi).into_iter().find(|p| named(p, "libonnxruntime.so.") && p.is_file())
    })
}

/// Where relative paths are looked up after the working directory: the checkout this binary was
/// built in, then every folder above the binary (`target/release/salm` sits two below its checkout).
pub fn search_roots() -> Vec<PathBuf> {
    let mut roots = vec![PathBuf::from(env!("CARGO_MANIFEST_DIR"))];
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(Path::to_path_buf));
    }
    roots
}

/// `path` as found: itself when it is absolute or exists from the working directory, else the first
/// of `roots` that holds it, else itself (so the error names the path as given).
pub fn locate_in(path: &Path, roots: &[PathBuf]) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_path_buf();
    }
    roots.iter().map(|root| root.join(path)).find(|p| p.exists()).unwrap_or_else(|| path.to_path_buf())
}

/// `locate_in` the `search_roots`: how a model path such as the default `models/rlnm.onnx` is found.
pub fn locate(path: &Path) -> PathBuf {
    locate_in(path, &search_roots())
}

/// The process's runtime, loading `library` on the first successful call.
pub(crate) fn runtime(library: &Path) -> Result<&'static ort::environment::Environment, RuntimeError> {
    let fail = |reason: String| RuntimeError::Library { path: library.to_path_buf(), reason };
    if !library.is_file() {
        return Err(fail("no such file".into()));
    }
    let mut slot = RUNTIME.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(env) = *slot {
        return Ok(env);
    }
    let builder = ort::init_from(library).map_err(|e| fail(e.to_string()))?;
    let env = builder.with_name("salm").build().map_err(|e| fail(e.to_string()))?;
    let env: &'static ort::environment::Environment = Box::leak(Box::new(env));
    *slot = Some(env);
    Ok(env)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wheel_scripts_ort_lib_installs_is_found_under_a_root() {
        let root = tempfile::tempdir().unwrap();
        assert_eq!(venv_library(root.path()), None);
        let capi = root.path().join("target/ort-venv/lib/python3.12/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        std::fs::write(capi.join("onnxruntime_pybind11_state.so"), "").unwrap();
        assert_eq!(venv_library(root.path()), None, "only libonnxruntime.so.* is the runtime");
        std::fs::write(capi.join("libonnxruntime.so.1.31.1"), "").unwrap();
        assert_eq!(venv_library(root.path()), Some(capi.join("libonnxruntime.so.1.31.1")));
    }

    #[test]
    fn a_relative_path_missing_here_is_found_in_the_first_root_that_holds_it() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        std::fs::create_dir_all(b.path().join("models")).unwrap();
        std::fs::write(b.path().join("models/x-only-in-b.onnx"), "").unwrap();
        let roots = [a.path().to_path_buf(), b.path().to_path_buf()];
        let rel = Path::new("models/x-only-in-b.onnx");
        assert_eq!(locate_in(rel, &roots), b.path().join(rel));
        let missing = Path::new("models/nowhere.onnx");
        assert_eq!(locate_in(missing, &roots), missing, "a path found nowhere stays as given");
        let absolute = a.path().join("models/x-only-in-b.onnx");
        assert_eq!(locate_in(&absolute, &roots), absolute, "an absolute path is never moved");
    }

    #[test]
    fn the_committed_models_are_found_from_the_checkout() {
        let found = locate(Path::new("models/rlnm.onnx"));
        assert!(found.is_file(), "{}", found.display());
    }
}
