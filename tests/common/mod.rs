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

/// Servo gains of the default arm under which a discrete PD at 1 kHz is
/// stable and its modes are lightly damped (kp N m/rad, kd N m s/rad).
#[allow(dead_code)]
pub const GAINS: [&str; 6] = [
    "joint.1.servo_kp=30",
    "joint.1.servo_kd=0.5",
    "joint.2.servo_kp=7",
    "joint.2.servo_kd=0.01",
    "joint.3.servo_kp=1",
    "joint.3.servo_kd=0.002",
];

/// Whether `python3` can import `modules` (comma separated, "" for none):
/// where it cannot, the checks that need them are skipped, saying so past
/// the test harness's capture, unless `FLEXARM_REQUIRE_PYTHON=1` (set by
/// `.ci/run`, which installs them) makes their absence a failure.
#[allow(dead_code)]
pub fn python_with(modules: &str) -> bool {
    let script = if modules.is_empty() {
        "pass".to_string()
    } else {
        format!("import {modules}")
    };
    let ok = std::process::Command::new("python3")
        .args(["-c", &script])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    let what = if modules.is_empty() {
        "python3".to_string()
    } else {
        format!("python3 with {modules}")
    };
    if !ok {
        assert!(
            std::env::var("FLEXARM_REQUIRE_PYTHON").as_deref() != Ok("1"),
            "FLEXARM_REQUIRE_PYTHON=1 but {what} is not available"
        );
        let _ = std::io::Write::write_all(
            &mut std::io::stderr(),
            format!("skipped: {what} is not available (set FLEXARM_REQUIRE_PYTHON=1 to fail instead)\n")
                .as_bytes(),
        );
    }
    ok
}
