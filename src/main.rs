use std::process::ExitCode;

use clap::Parser;
use safecast::cli::{Cli, EXIT_ERROR, error_chain};

fn main() -> ExitCode {
    pin_compute_threads();
    let cli = Cli::parse();
    let result = cli.run();
    // Every renderer is gone: release EGL before `exit` runs the libraries' destructors.
    safecast::render::gl::shutdown();
    match result {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        Err(err) => {
            eprintln!("error: {}", error_chain(&err));
            ExitCode::from(EXIT_ERROR)
        }
    }
}

/// candle 0.11 works out its thread count on every matmul when `RAYON_NUM_THREADS` is unset,
/// reading `/proc/cpuinfo` each time (7.7% of a learned-policy inference). Setting the variable
/// once, to the count candle would find, keeps every result bit for bit and drops that cost.
fn pin_compute_threads() {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    let threads = candle_core::utils::get_num_threads();
    // SAFETY: this runs first in `main`, before any thread exists, so nothing else reads or
    // writes the environment while it is changed.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", threads.to_string()) };
}
