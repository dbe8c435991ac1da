//! The `econ` command line: runs, explains, validates and sweeps graph files, and manages the
//! cache. Only the CLI prints, reads environment variables or chooses paths.

mod builtin;
mod cli;
mod progress;
mod slurm;

fn main() {
    restore_default_sigpipe();
    std::process::exit(cli::main());
}

/// Rust ignores SIGPIPE, so printing to a closed pipe (`econ nodes | head`) is an error, and
/// `println!` panics on it. A command-line tool should end quietly there, as `cat` does.
fn restore_default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in `main`, before any thread exists; SIG_DFL is always valid.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
