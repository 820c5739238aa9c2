//! The compute threads flush subnormals (`infer_model::cpu`): every thread of rayon's global
//! pool, on which burn's `flex` backend and gemm run, not only the one that set it up. Its own
//! test binary, since the global pool is built once per process.

#[test]
fn every_pool_thread_flushes_subnormals_and_the_pool_is_set_up_once() {
    infer_model::cpu::init_compute_threads(true).unwrap();
    let halved: Vec<f32> = rayon::broadcast(|_| std::hint::black_box(f32::MIN_POSITIVE) * std::hint::black_box(0.5f32));
    assert!(!halved.is_empty());
    if cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) {
        assert!(halved.iter().all(|&x| x == 0.0), "{halved:?}");
    }
    let again = infer_model::cpu::init_compute_threads(true).unwrap_err().to_string();
    assert!(again.contains("compute threads"), "{again}");
}
