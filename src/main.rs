//! `infer`: the command-line face of the harness. It parses arguments, calls the library
//! crates and maps the outcome to an exit code (0 success, 1 a check failed, 2 an error).

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => std::process::exit(code),
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::exit(2);
        }
    }
}
