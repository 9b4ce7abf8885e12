//! fiblets (Python): the fiblets toolkit as the CPython extension module `fiblets._fiblets`,
//! wrapped by the pure-Python package `fiblets` (`bindings/python/python/fiblets`).
//!
//! Build and install it with one `pip install ./bindings/python` (maturin is the build
//! backend; an abi3 wheel for CPython ≥ 3.9). From Python:
//!
//! ```python
//! import fiblets
//! t = fiblets.load("in.trk")                  # points (N, 3) float32 RAS+ mm, offsets uint64
//! data, report = fiblets.encode(t.points, t.offsets)   # `.fiblet` bytes + the error report
//! back = fiblets.decode(data)
//! rgba, ids, camera = fiblets.render(back, size=(640, 480))
//! ```
//!
//! This crate holds the Rust half: every function takes and returns plain Python objects and
//! numpy arrays (dicts of arrays for a tractogram, see [`convert`]) and releases the GIL while
//! it reads, writes, encodes, decodes or renders. Errors become Python exceptions
//! ([`errors`]): `ValueError` for bad input, `OSError` for files, each naming the file and the
//! byte or streamline. Points go to numpy without a copy (the reader's buffer becomes the
//! array's). The `render` feature (on by default) draws through `fiblet-gpu` ([`render`]).
//!
//! The crate is its own Cargo workspace, outside the root one, so that `cargo test --workspace`
//! never builds or links against Python. The only `unsafe` is the global allocator of
//! [`huge_pages`] (the system's, with large blocks advised to transparent huge pages).
#![deny(unsafe_code)]

mod codec;
mod convert;
mod errors;
#[allow(unsafe_code)]
mod huge_pages;
mod reader;
#[cfg(feature = "render")]
mod render;

use pyo3::prelude::*;

#[global_allocator]
static ALLOC: huge_pages::HugePageAlloc = huge_pages::HugePageAlloc;

/// The extension module (`fiblets._fiblets`); `fiblets/__init__.py` is the public face.
#[pymodule]
fn _fiblets(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(convert::load, m)?)?;
    m.add_function(wrap_pyfunction!(convert::save, m)?)?;
    m.add_function(wrap_pyfunction!(codec::encode, m)?)?;
    m.add_function(wrap_pyfunction!(codec::decode, m)?)?;
    m.add_function(wrap_pyfunction!(codec::compare, m)?)?;
    m.add_class::<reader::Reader>()?;
    #[cfg(feature = "render")]
    m.add_function(wrap_pyfunction!(render::render, m)?)?;
    m.add("HAS_RENDER", cfg!(feature = "render"))?;
    m.add("CHUNK_POINTS", fiblet_format::CHUNK_POINTS)?;
    Ok(())
}
