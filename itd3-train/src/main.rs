//! `itd3-train`: trains TD3/ITD3 navigation policies on the CPU, evaluates weight files through
//! the embedded runtime, exports weight files and compares algorithms. The commands live in
//! the library ([`itd3_train::cli`]); this binary parses the arguments and dispatches.

use clap::Parser;

fn main() -> std::process::ExitCode {
    itd3_train::cli::run(itd3_train::cli::Cli::parse())
}
