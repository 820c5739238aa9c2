//! `infer`: the command-line face of the harness. It parses arguments, calls the library
//! crates and maps the outcome to an exit code (0 success, 1 a check failed, 2 an error).

mod cli;

use clap::Parser;

/// Tensor code allocates and frees buffers of tens of megabytes every step. glibc's malloc and
/// mimalloc's defaults both hand such buffers back to the kernel, and every reuse then
/// page-faults and zeroes the memory again: a quarter of a training step in profiles
/// (`clear_page_erms`). mimalloc with purging off keeps freed memory for reuse.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc options (numbers from its v2 `mimalloc.h`, pinned by the crate version).
const MI_OPTION_ARENA_EAGER_COMMIT: libmimalloc_sys::mi_option_t = 4;
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Keeps freed memory (no purging) and commits arenas eagerly. `bench train` at 256 x 256:
/// 100 ms per frame-sample with mimalloc's defaults, 75 ms with these (2-core machine).
#[allow(unsafe_code)]
fn tune_allocator() {
    // SAFETY: `mi_option_set` only stores an integer in mimalloc's option table; both options
    // are read when memory is purged or an arena is created, so setting them at any time is
    // sound.
    unsafe {
        libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1);
        libmimalloc_sys::mi_option_set(MI_OPTION_ARENA_EAGER_COMMIT, 1);
    }
}

fn main() {
    tune_allocator();
    let args = cli::Cli::parse();
    let setup = infer_model::cpu::flush_from_env().and_then(infer_model::cpu::init_compute_threads);
    match setup.and_then(|()| cli::run(args)) {
        Ok(code) => std::process::exit(code),
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::exit(2);
        }
    }
}
