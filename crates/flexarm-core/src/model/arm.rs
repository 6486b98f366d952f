//! Validated description of a flexible arm: links, geared joints, payload,
//! damping. These are the core's input types; the config layer builds them.

use crate::error::ModelError;

/// Bending section of a link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    /// `EI`, N m^2.
    pub flexural_rigidity: f64,
    /// `m`, kg/m.
    pub mass_per_length: f64,
}

impl Section {
    /// Rectangular section from material and dimensions (SI units).
    pub fn rectangular(youngs_modulus: f64, density: f64, width: f64, thickness: f64) -> Self {
        Section {
            flexural_rigidity: youngs_modulus * width * thickness.powi(3) / 12.0,
            mass_per_length: density * width * thickness,
        }
    }
}

/// One flexible link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// m.
    pub length: f64,
    /// Hermite elements along the link, 1..=200.
    pub elements: usize,
    /// Bending section.
    pub section: Section,
}

/// A geared motor at the root of a link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joint {
    /// `N`, motor turns per link turn.
    pub gear_ratio: f64,
    /// `J_m`, kg m^2, motor side.
    pub motor_inertia: f64,
    /// `J_g2`, kg m^2, link side.
    pub gear_inertia: f64,
    /// Extra hub inertia, kg m^2, link side.
    pub hub_inertia: f64,
    /// `b_m`, N m s/rad, motor side.
    pub motor_damping: f64,
    /// `b_s`, N m s/rad, link side.
    pub shaft_damping: f64,
    /// Motor mass at the joint, kg.
    pub mass: f64,
    /// The joint's position servo: used by the `servo` condition of the
    /// linear model and by the pinned-free joints of the nonlinear model.
    pub servo: Servo,
}

/// PD servo of a joint on its joint angle: the motor torque is
/// `kp (theta_ref - theta) + kd (theta_ref' - theta')` plus any commanded
/// torque. `kp = kd = 0` is a joint with no servo (pinned-free); `kp -> inf`
/// holds the joint (clamped-free).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Servo {
    /// Proportional gain, N m/rad.
    pub kp: f64,
    /// Derivative gain, N m s/rad.
    pub kd: f64,
}

impl Default for Joint {
    fn default() -> Self {
        Joint {
            gear_ratio: 70.0,
            motor_inertia: 3.9e-7,
            gear_inertia: 0.0,
            hub_inertia: 0.0,
            motor_damping: 0.0,
            shaft_damping: 0.0,
            mass: 0.0,
            servo: Servo::default(),
        }
    }
}

impl Joint {
    /// Hub inertia reflected to the link side, `J_h = N^2 J_m + J_g2 + J_hub` (kg m^2).
    pub fn reflected_inertia(&self) -> f64 {
        self.gear_ratio * self.gear_ratio * self.motor_inertia + self.gear_inertia + self.hub_inertia
    }

    /// Hub friction reflected to the link side, `b_h = N^2 b_m + b_s` (N m s/rad).
    pub fn reflected_friction(&self) -> f64 {
        self.gear_ratio * self.gear_ratio * self.motor_damping + self.shaft_damping
    }
}

/// Tip payload at the end of the last link.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Payload {
    /// Whether the payload is on the arm.
    pub enabled: bool,
    /// kg.
    pub mass: f64,
    /// kg m^2 about the tip.
    pub inertia: f64,
}

impl Payload {
    /// `(mass, inertia)` as seen by the model: zero when disabled.
    pub fn effective(&self) -> (f64, f64) {
        if self.enabled {
            (self.mass, self.inertia)
        } else {
            (0.0, 0.0)
        }
    }
}

/// Structural (material) damping of the flexible modes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Structural {
    /// The same damping ratio `zeta` on every flexible mode of the model.
    ModalRatio(f64),
    /// `C = alpha M + beta K` (alpha in 1/s, beta in s).
    Rayleigh {
        /// Mass-proportional coefficient, 1/s.
        alpha: f64,
        /// Stiffness-proportional coefficient, s.
        beta: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
/// Damping of the arm: structural and hub friction.
pub struct Damping {
    /// Off: no structural damping and no hub friction (energy is conserved).
    pub enabled: bool,
    /// Damping of the flexible modes.
    pub structural: Structural,
}

impl Default for Damping {
    fn default() -> Self {
        Damping {
            enabled: true,
            structural: Structural::ModalRatio(0.01),
        }
    }
}

/// A planar arm of 1 to 3 flexible links in series, joint `i` at the root
/// of link `i`, payload at the tip of the last link.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    links: Vec<Link>,
    joints: Vec<Joint>,
    /// Tip payload.
    pub payload: Payload,
    /// Damping.
    pub damping: Damping,
}

/// Most links an arm has.
pub const MAX_LINKS: usize = 3;
/// Most elements per link.
pub const MAX_ELEMENTS: usize = 200;

/// The range a scalar parameter must lie in: the one range check of the
/// core, used by [`Arm::new`] and by the app's scenario validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    /// Any finite number.
    Finite,
    /// A finite number > 0.
    Positive,
    /// A finite number >= 0.
    NonNegative,
    /// `0 <= x < 1` (a damping ratio).
    Fraction,
    /// `min <= x <= max`, said as `allowed`: a physical size whose
    /// extremes no arm has and the numerics cannot carry.
    Between {
        /// Smallest value.
        min: f64,
        /// Largest value.
        max: f64,
        /// The range in words.
        allowed: &'static str,
    },
}

impl Bound {
    /// Whether `x` lies in the range.
    pub fn contains(self, x: f64) -> bool {
        x.is_finite()
            && match self {
                Bound::Finite => true,
                Bound::Positive => x > 0.0,
                Bound::NonNegative => x >= 0.0,
                Bound::Fraction => (0.0..1.0).contains(&x),
                Bound::Between { min, max, .. } => (min..=max).contains(&x),
            }
    }

    /// The range in words, for messages.
    pub fn allowed(self) -> &'static str {
        match self {
            Bound::Finite => "a finite number",
            Bound::Positive => "a finite number > 0",
            Bound::NonNegative => "a finite number >= 0",
            Bound::Fraction => "0 <= ratio < 1",
            Bound::Between { allowed, .. } => allowed,
        }
    }

    /// `Ok(x)` when `x` lies in the range, else the core's error naming
    /// `what` (and `index`, 1-based, 0 for none).
    pub fn check(self, what: &'static str, index: usize, x: f64) -> Result<f64, ModelError> {
        if self.contains(x) {
            Ok(x)
        } else {
            Err(ModelError::OutOfRange {
                what,
                index,
                value: x,
                allowed: self.allowed(),
            })
        }
    }
}

/// The allowed range of every arm parameter. The physical sizes are
/// bounded far beyond any arm (a link from 1 mm to 1 km, a section from a
/// micrometre to 10 m) but well inside what the numerics carry: a
/// `length = 1e-300` is refused here, naming its key, not deep in an
/// eigensolver.
pub mod bounds {
    use super::Bound;
    const fn between(min: f64, max: f64, allowed: &'static str) -> Bound {
        Bound::Between { min, max, allowed }
    }
    /// Link length, m.
    pub const LENGTH: Bound = between(1e-3, 1e3, "a finite number > 0, from 1e-3 to 1e3 (m)");
    /// Young's modulus, Pa.
    pub const YOUNGS_MODULUS: Bound = between(1e3, 1e13, "a finite number > 0, from 1e3 to 1e13 (Pa)");
    /// Density, kg/m^3.
    pub const DENSITY: Bound = between(1.0, 1e5, "a finite number > 0, from 1 to 1e5 (kg/m^3)");
    /// Section width and thickness, m.
    pub const DIMENSION: Bound = between(1e-6, 10.0, "a finite number > 0, from 1e-6 to 10 (m)");
    /// Flexural rigidity `EI`, N m^2.
    pub const FLEXURAL_RIGIDITY: Bound =
        between(1e-9, 1e12, "a finite number > 0, from 1e-9 to 1e12 (N m^2)");
    /// Mass per length, kg/m.
    pub const MASS_PER_LENGTH: Bound = between(1e-6, 1e6, "a finite number > 0, from 1e-6 to 1e6 (kg/m)");
    /// Gear ratio.
    pub const GEAR_RATIO: Bound = between(1e-3, 1e6, "a finite number > 0, from 1e-3 to 1e6");
    /// Inertias, frictions and masses of a joint; payload mass and inertia;
    /// Rayleigh coefficients.
    pub const NON_NEGATIVE: Bound = between(0.0, 1e6, "a finite number >= 0, at most 1e6");
    /// Modal damping ratio.
    pub const DAMPING_RATIO: Bound = Bound::Fraction;
    /// Tip deflection of an excitation, m.
    pub const DEFLECTION: Bound = between(-1e3, 1e3, "a finite number from -1e3 to 1e3 (m)");
    /// Joint torque of an excitation, N m.
    pub const TORQUE: Bound = between(-1e6, 1e6, "a finite number from -1e6 to 1e6 (N m)");
    /// A time span (pulse, move), s.
    pub const SPAN: Bound = between(1e-6, 1e6, "a finite number > 0, from 1e-6 to 1e6 (s)");
    /// A start time, s.
    pub const START: Bound = between(0.0, 1e6, "a finite number >= 0, at most 1e6 (s)");
    /// A joint angle (initial state, move), rad.
    pub const ANGLE: Bound = between(-1e3, 1e3, "a finite number from -1e3 to 1e3 (rad)");
    /// A joint rate (initial state), rad/s.
    pub const RATE: Bound = between(-1e3, 1e3, "a finite number from -1e3 to 1e3 (rad/s)");
    /// A servo gain (N m/rad, N m s/rad).
    pub const GAIN: Bound = between(0.0, 1e9, "a finite number >= 0, at most 1e9");
    /// A row of the paper's tables (amplitude, omega, eta): finite, and
    /// small enough that the energy `A^2 (omega^2 + eta^2)` stays finite.
    pub const TABLE_VALUE: Bound = between(-1e50, 1e50, "a finite number of magnitude at most 1e50");
}

impl Arm {
    /// A validated arm: every parameter checked against [`bounds`].
    pub fn new(
        links: Vec<Link>,
        joints: Vec<Joint>,
        payload: Payload,
        damping: Damping,
    ) -> Result<Self, ModelError> {
        if links.is_empty() || links.len() > MAX_LINKS {
            return Err(ModelError::LinkCount(links.len()));
        }
        if joints.len() != links.len() {
            return Err(ModelError::JointCount {
                links: links.len(),
                joints: joints.len(),
            });
        }
        for (i, l) in links.iter().enumerate() {
            let i = i + 1;
            bounds::LENGTH.check("link length", i, l.length)?;
            bounds::FLEXURAL_RIGIDITY.check("link flexural rigidity", i, l.section.flexural_rigidity)?;
            bounds::MASS_PER_LENGTH.check("link mass per length", i, l.section.mass_per_length)?;
            if l.elements == 0 || l.elements > MAX_ELEMENTS {
                return Err(ModelError::Elements {
                    link: i,
                    value: l.elements,
                });
            }
        }
        for (i, j) in joints.iter().enumerate() {
            let i = i + 1;
            bounds::GEAR_RATIO.check("joint gear ratio", i, j.gear_ratio)?;
            bounds::NON_NEGATIVE.check("joint motor inertia", i, j.motor_inertia)?;
            bounds::NON_NEGATIVE.check("joint gear inertia", i, j.gear_inertia)?;
            bounds::NON_NEGATIVE.check("joint hub inertia", i, j.hub_inertia)?;
            bounds::NON_NEGATIVE.check("joint motor damping", i, j.motor_damping)?;
            bounds::NON_NEGATIVE.check("joint shaft damping", i, j.shaft_damping)?;
            bounds::NON_NEGATIVE.check("joint mass", i, j.mass)?;
            bounds::GAIN.check("joint servo kp", i, j.servo.kp)?;
            bounds::GAIN.check("joint servo kd", i, j.servo.kd)?;
        }
        bounds::NON_NEGATIVE.check("payload mass", 0, payload.mass)?;
        bounds::NON_NEGATIVE.check("payload inertia", 0, payload.inertia)?;
        match damping.structural {
            Structural::ModalRatio(z) => {
                bounds::DAMPING_RATIO.check("damping ratio", 0, z)?;
            }
            Structural::Rayleigh { alpha, beta } => {
                bounds::NON_NEGATIVE.check("rayleigh alpha", 0, alpha)?;
                bounds::NON_NEGATIVE.check("rayleigh beta", 0, beta)?;
            }
        }
        Ok(Arm {
            links,
            joints,
            payload,
            damping,
        })
    }

    /// The same arm with another payload.
    pub fn with_payload(&self, payload: Payload) -> Result<Arm, ModelError> {
        Arm::new(self.links.clone(), self.joints.clone(), payload, self.damping)
    }

    /// The same arm with other damping.
    pub fn with_damping(&self, damping: Damping) -> Result<Arm, ModelError> {
        Arm::new(self.links.clone(), self.joints.clone(), self.payload, damping)
    }

    /// The same arm meshed with `elements` elements on every link.
    pub fn with_elements(&self, elements: usize) -> Result<Arm, ModelError> {
        let links = self.links.iter().map(|l| Link { elements, ..*l }).collect();
        Arm::new(links, self.joints.clone(), self.payload, self.damping)
    }

    /// The same arm with every joint's servo replaced by `servo(joint index)`.
    pub fn with_servo(&self, servo: impl Fn(usize) -> Servo) -> Result<Arm, ModelError> {
        let joints = self
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| Joint {
                servo: servo(i),
                ..*j
            })
            .collect();
        Arm::new(self.links.clone(), joints, self.payload, self.damping)
    }

    /// The links, base first.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// The joints, base first (joint `i` at the root of link `i`).
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Number of joints (= links).
    pub fn joint_count(&self) -> usize {
        self.links.len()
    }

    /// Total length of the straight arm, m.
    pub fn length(&self) -> f64 {
        self.links.iter().map(|l| l.length).sum()
    }

    /// Distance from joint 1 to joint `i` (0-based), m.
    pub fn joint_position(&self, i: usize) -> f64 {
        self.links[..i].iter().map(|l| l.length).sum()
    }

    /// Total moving mass: links, motors at joints 2.., payload (kg).
    pub fn total_mass(&self) -> f64 {
        let links: f64 = self
            .links
            .iter()
            .map(|l| l.length * l.section.mass_per_length)
            .sum();
        let motors: f64 = self.joints.iter().skip(1).map(|j| j.mass).sum();
        links + motors + self.payload.effective().0
    }

    /// Hub friction of joint `i` as the model sees it (zero with damping off).
    pub fn hub_friction(&self, i: usize) -> f64 {
        if self.damping.enabled {
            self.joints[i].reflected_friction()
        } else {
            0.0
        }
    }
}
