use std::process::ExitCode;

use clap::Parser;
use safecast::cli::{Cli, EXIT_ERROR};

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = cli.run();
    // Every renderer is gone: release EGL before `exit` runs the libraries' destructors.
    safecast::render::gl::shutdown();
    match result {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(EXIT_ERROR)
        }
    }
}
