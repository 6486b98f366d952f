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
