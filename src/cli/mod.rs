//! The command line: one module per subcommand, each with its `Args` and `run`.
//!
//! Commands print through [`write_stdout`] (the macros `out!` and `outln!`, `print!` and `println!`
//! whose error is returned with `?`), never through `print!`: on a full disk (`deltaloop run >
//! /dev/full`) `print!` panics (exit 101), where this ends the command with one line, `error: writing
//! standard output: No space left on device (os error 28)`, and exit 2. (A closed pipe never gets that
//! far: SIGPIPE ends the program first, see main.rs.)

/// `print!` to standard output, returning the error: `out!("{table}")?`.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!($($arg)*))
    };
}

/// `println!` to standard output, returning the error: `outln!("{line}")?`.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

pub mod bench;
pub mod budget;
pub mod design;
pub mod flags;
pub mod joint;
pub mod margins;
pub mod monitor;
pub mod output;
pub mod plant;
pub mod replay;
pub mod run;
pub mod soak;
pub mod stream;
pub mod study;
pub mod timeline;
pub mod worker;

/// Writes `text` to standard output and flushes it (nothing is left in the buffer for the exit to drop
/// silently).
///
/// # Errors
/// The write's error (a full disk: `ENOSPC`), as `writing standard output: ...`.
pub fn write_stdout(text: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_fmt(text)
        .and_then(|()| stdout.flush())
        .map_err(|e| anyhow::anyhow!("writing standard output: {e}"))
}
