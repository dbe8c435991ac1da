//! The `econ` command line: runs, explains, validates and sweeps graph files, and manages the
//! cache. Only the CLI prints, reads environment variables or chooses paths.

mod builtin;
mod cli;
mod progress;
mod slurm;

fn main() {
    std::process::exit(cli::main());
}
