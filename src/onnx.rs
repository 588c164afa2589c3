//! ONNX Runtime, loaded once per process and shared by every model the server runs (the RLNM, the
//! NaviSTAR model, CADRL, SRNN). `ort` is built with `load-dynamic`: the library is found at run
//! time, from a setting or `ORT_DYLIB_PATH`, and a missing or wrong library is an error that names
//! the fix, never a panic.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The environment variable naming the ONNX Runtime shared library.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

const FIX_LIBRARY: &str = "install the ONNX Runtime wheel (`pip install onnxruntime==1.31.1`, or run \
     scripts/ort-lib, which prints the path) and point ORT_DYLIB_PATH (or the `ort_library` setting) at its \
     onnxruntime/capi/libonnxruntime.so.1.31.1";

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

/// Where to find the ONNX Runtime library: the setting, else `ORT_DYLIB_PATH`.
pub fn library_path(setting: Option<&Path>) -> Result<PathBuf, RuntimeError> {
    if let Some(p) = setting {
        return Ok(p.to_path_buf());
    }
    match std::env::var_os(ORT_DYLIB_ENV) {
        Some(p) if !p.is_empty() => Ok(PathBuf::from(p)),
        _ => Err(RuntimeError::NoLibrary),
    }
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
