//! With the `sumo` feature the `infer` binary and its tests embed CPython: point the loader at the libpython
//! pyo3 linked against (without an rpath it would pick the system one, which has no libsumo).
fn main() {
    #[cfg(feature = "sumo")]
    pyo3_build_config::add_libpython_rpath_link_args();
}
