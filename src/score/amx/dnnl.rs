//! The oneDNN binding, loaded at run time (as `ort` loads ONNX Runtime), so the binary
//! builds and runs where oneDNN is absent: only `dnnl_gemm_bf16bf16f32`, `dnnl_version`
//! and libgomp's `omp_set_num_threads`/`omp_get_max_threads` are used.
//!
//! The library is looked up like ONNX Runtime: `DNNL_DYLIB_PATH`, then the `lib` folder of
//! python3's prefix (where the PyPI wheel `onednn-cpu-gomp` puts `libdnnl.so.3`), then the
//! system library folders and `ldconfig -p`.

use crate::{Error, Result};
use std::ffi::{c_char, c_float, c_int, c_uint};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The one-line install hint shown when oneDNN is missing.
pub const INSTALL_HINT: &str = "install oneDNN with `python3 -m pip install onednn-cpu-gomp==2023.2.0`, or set DNNL_DYLIB_PATH to its libdnnl.so.3";

type GemmBf16 = unsafe extern "C" fn(
    c_char,
    c_char,
    i64,
    i64,
    i64,
    c_float,
    *const u16,
    i64,
    *const u16,
    i64,
    c_float,
    *mut c_float,
    i64,
) -> c_int;

#[repr(C)]
struct DnnlVersion {
    major: c_int,
    minor: c_int,
    patch: c_int,
    hash: *const c_char,
    cpu_runtime: c_uint,
    gpu_runtime: c_uint,
}

type VersionFn = unsafe extern "C" fn() -> *const DnnlVersion;
type SetThreadsFn = unsafe extern "C" fn(c_int);
type MaxThreadsFn = unsafe extern "C" fn() -> c_int;

/// A loaded oneDNN: its GEMM entry point and version.
pub struct Dnnl {
    path: PathBuf,
    version: (i32, i32, i32),
    gemm: GemmBf16,
    set_threads: Option<SetThreadsFn>,
    max_threads: Option<MaxThreadsFn>,
    // Kept alive for the process: the function pointers above point into it.
    _lib: libloading::Library,
}

impl std::fmt::Debug for Dnnl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dnnl")
            .field("path", &self.path)
            .field("version", &self.version)
            .finish()
    }
}

impl Dnnl {
    /// Loads the library at `path`.
    pub fn open(path: &Path) -> Result<Self> {
        let fail = |why: String| {
            Error::Runtime(format!(
                "oneDNN: cannot load {}: {why}; {INSTALL_HINT}",
                path.display()
            ))
        };
        // SAFETY: loading a shared library runs its initialisers; libdnnl's are benign.
        let lib = unsafe { libloading::Library::new(path) }.map_err(|e| fail(e.to_string()))?;
        // SAFETY: the symbol types match oneDNN 3's C API (dnnl.h) and libgomp's omp.h.
        unsafe {
            let gemm: GemmBf16 = *lib
                .get::<GemmBf16>(b"dnnl_gemm_bf16bf16f32\0")
                .map_err(|e| fail(e.to_string()))?;
            let version_fn: VersionFn = *lib
                .get::<VersionFn>(b"dnnl_version\0")
                .map_err(|e| fail(e.to_string()))?;
            let v = version_fn();
            if v.is_null() {
                return Err(fail("dnnl_version returned null".into()));
            }
            let version = ((*v).major, (*v).minor, (*v).patch);
            if version.0 < 3 {
                return Err(fail(format!(
                    "oneDNN {}.{} is too old (need 3.x)",
                    version.0, version.1
                )));
            }
            let set_threads = lib
                .get::<SetThreadsFn>(b"omp_set_num_threads\0")
                .ok()
                .map(|s| *s);
            let max_threads = lib
                .get::<MaxThreadsFn>(b"omp_get_max_threads\0")
                .ok()
                .map(|s| *s);
            Ok(Self {
                path: path.to_path_buf(),
                version,
                gemm,
                set_threads,
                max_threads,
                _lib: lib,
            })
        }
    }

    /// The process-wide oneDNN, loaded once from [`find_dnnl`]; a failure is remembered so
    /// every caller sees the same one-line error.
    pub fn global() -> Result<&'static Dnnl> {
        static LIB: OnceLock<std::result::Result<Dnnl, String>> = OnceLock::new();
        LIB.get_or_init(|| {
            let path = find_dnnl().map_err(|e| e.to_string())?;
            Dnnl::open(&path).map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|e| Error::Runtime(e.clone()))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `major.minor`, as in "oneDNN 3.2".
    pub fn version_string(&self) -> String {
        format!("{}.{}", self.version.0, self.version.1)
    }

    /// OpenMP's thread count for a call from this thread, where libgomp exposes it.
    pub fn max_threads(&self) -> Option<usize> {
        // SAFETY: omp_get_max_threads takes nothing and only reads the calling thread's ICV.
        self.max_threads.map(|f| unsafe { f() }.max(1) as usize)
    }

    /// Makes oneDNN calls from the current thread single-threaded (OpenMP's per-thread
    /// `nthreads-var`), for calls made inside rayon tasks.
    pub fn single_threaded_here(&self) {
        thread_local! {
            static DONE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
        }
        if let Some(f) = self.set_threads {
            DONE.with(|done| {
                if !done.get() {
                    // SAFETY: sets only the calling thread's OpenMP ICV.
                    unsafe { f(1) };
                    done.set(true);
                }
            });
        }
    }

    /// `c[rows, n] = a[rows, k] · b[n, k]ᵀ` in bf16 with f32 accumulation (row-major).
    pub fn gemm_nt(
        &self,
        a: &[u16],
        b: &[u16],
        rows: usize,
        n: usize,
        k: usize,
        c: &mut [f32],
    ) -> Result<()> {
        assert!(a.len() >= rows * k && b.len() >= n * k && c.len() >= rows * n);
        if rows == 0 || n == 0 {
            return Ok(());
        }
        if k == 0 {
            c[..rows * n].fill(0.0);
            return Ok(());
        }
        // SAFETY: the assert bounds every access: A is rows×k (lda k), B is n×k read
        // transposed (ldb k), C is rows×n (ldc n).
        let status = unsafe {
            (self.gemm)(
                b'N' as c_char,
                b'T' as c_char,
                rows as i64,
                n as i64,
                k as i64,
                1.0,
                a.as_ptr(),
                k as i64,
                b.as_ptr(),
                k as i64,
                0.0,
                c.as_mut_ptr(),
                n as i64,
            )
        };
        if status != 0 {
            return Err(Error::Runtime(format!(
                "oneDNN: dnnl_gemm_bf16bf16f32 failed with status {status} ({rows}×{k}×{n})"
            )));
        }
        Ok(())
    }
}

/// Finds `libdnnl.so.3`: `DNNL_DYLIB_PATH`, python3's prefix `lib` folder (the PyPI wheel),
/// `/usr/lib`, `/usr/local/lib`, `/usr/lib/x86_64-linux-gnu`, then `ldconfig -p`.
pub fn find_dnnl() -> Result<PathBuf> {
    crate::util::dylib::Library {
        stem: "libdnnl.so.3",
        env: "DNNL_DYLIB_PATH",
        python: "import sys, os; print(os.path.join(sys.prefix, 'lib'))",
        python_what: "python3's prefix lib folder",
        hint: INSTALL_HINT,
    }
    .find()
}
