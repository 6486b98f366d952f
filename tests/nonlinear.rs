//! The floating-frame nonlinear model against the linear model and against
//! closed-form and independent rigid-body references.

mod common;

use flexarm::config::Scenario;
use flexarm::model::BoundaryCondition;
use flexarm::nonlinear::{Nonlinear, Options};
use flexarm::modal::modal_basis;
use flexarm::model::second_order;

#[test]
fn scratch_linearisation() {
    let s = Scenario::builtin();
    for bc in BoundaryCondition::BOTH {
        let nl = Nonlinear::new(&s.arm, bc, &Options::open_loop(3)).unwrap();
        let q = vec![0.0; nl.size()];
        let (w, _) = nl.linearised(&q).unwrap();
        let lin = modal_basis(&second_order(&s.arm, bc)).unwrap();
        for i in 0..8 {
            println!("{bc} {} {} {:e}", w[i], lin.omega[i], (w[i] - lin.omega[i]) / lin.omega[i].max(1e-9));
        }
    }
}

#[test]
fn scratch_energy() {
    use flexarm::sim::Excitation;
    use flexarm::nonlinear::NonlinearSim;
    let mut s = Scenario::builtin();
    let mut arm = s.arm.clone();
    arm.damping.enabled = false;
    s.arm = arm;
    let ex = Excitation::InitialState { angles: [0.3, -0.5, 0.8], velocities: [3.0, 0.0, -3.0] };
    for bc in BoundaryCondition::BOTH {
        let sim = NonlinearSim::new(&s.arm, bc, &Options::open_loop(3), &[], ex, 1e-3).unwrap();
        let t0 = std::time::Instant::now();
        let r = sim.run(10001).unwrap();
        let e0 = r.energy[0];
        let drift = r.energy.iter().map(|e| (e - e0).abs()).fold(0.0, f64::max) / e0;
        println!("{bc}: {:?} E0={e0} drift={drift:e} theta1_end={}", t0.elapsed(), r.columns[0].last().unwrap());
    }
}

#[test]
fn scratch_bench() {
    use flexarm::nonlinear::{Move, NonlinearSim, Profile, Servo};
    use flexarm::sim::Excitation;
    let s = Scenario::builtin();
    let servo = vec![Servo { kp: 30.0, kd: 3.0 }, Servo { kp: 7.0, kd: 0.8 }, Servo { kp: 1.0, kd: 0.1 }];
    let options = Options { servo, stiffening: true };
    let mv = |joint, to| Move { joint, from: 0.0, to, start: 0.0, duration: 2.0, profile: Profile::Cycloidal };
    let moves = [mv(0, 1.0), mv(1, -0.8), mv(2, 0.6)];
    for bc in BoundaryCondition::BOTH {
        let sim = NonlinearSim::new(&s.arm, bc, &options, &moves, Excitation::None, 1e-3).unwrap();
        for _ in 0..4 {
            let t0 = std::time::Instant::now();
            let r = sim.run(10001).unwrap();
            println!("{bc}: {:?} {}", t0.elapsed(), r.len());
        }
    }
}
