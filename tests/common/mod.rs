//! Helpers of the binary tests.

/// Runs the `flexarm` binary.
pub fn flexarm(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_flexarm"))
        .args(args)
        .output()
        .expect("run flexarm")
}

pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
