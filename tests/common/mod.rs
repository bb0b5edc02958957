//! Helpers shared by the integration tests that run the `deltaloop` binary.

use std::process::{Command, Output};

/// Runs `cmd` to completion and asserts that it succeeded, showing its stderr otherwise.
pub fn output_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("running the command");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}
