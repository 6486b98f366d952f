//! What an FMU of one condition of a scenario holds: its variables (value
//! references, names, units, causality), its identity, and its
//! `modelDescription.xml`. The library (at instantiation) and the writer
//! (`flexarm fmu`, `flexarm.fmu`) both read this one description, so the
//! value references the XML declares are those the library serves.

use std::fmt::Write as _;

use flexarm_core::control::closed::Law;
use flexarm_core::engine;
use flexarm_core::input::Waveform;
use flexarm_core::model::BoundaryCondition;
use flexarm_core::scenario::{ModelKind, Scenario};

/// The FMI version of the unit: FMI 2.0 co-simulation, the version every
/// importer the docs name reads (FMPy, OMSimulator, Simulink's FMU block,
/// Dymola).
pub const FMI_VERSION: &str = "2.0";
/// The model identifier: the shared library is `binaries/<platform>/flexarm.<ext>`.
pub const MODEL_IDENTIFIER: &str = "flexarm";
/// The scenario file inside the unit's `resources` folder.
pub const SCENARIO_FILE: &str = "scenario.toml";
/// The condition's name inside the unit's `resources` folder.
pub const CONDITION_FILE: &str = "condition.txt";

/// Why a scenario cannot become an FMU.
#[derive(Debug, Clone, PartialEq)]
pub struct Refused(pub String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Refused {}

/// Who sets a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// The importer, at every communication point.
    Input,
    /// The unit.
    Output,
    /// The importer, before initialisation (a scenario key).
    Parameter,
}

/// What an input variable drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drive {
    /// A joint torque (N m, link side), added to the scenario's own.
    Torque(usize),
    /// A servo's commanded angle (rad): adds `kp θc`.
    Angle(usize),
    /// A servo's commanded rate (rad/s): adds `kd θc'`.
    Rate(usize),
}

/// One variable of the unit.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// The name (for a parameter, the scenario key as `--set` takes it).
    pub name: String,
    pub causality: Causality,
    pub unit: &'static str,
    pub description: String,
    /// Start value (a parameter's value in the scenario; 0 for the others).
    pub start: f64,
    /// A parameter's range.
    pub min: f64,
    pub max: f64,
    /// The range in words, for messages.
    pub allowed: &'static str,
    /// An input's target.
    pub drive: Option<Drive>,
}

/// The variables of one condition of a scenario, in value-reference order:
/// the inputs, the outputs (the output schema's columns), the parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Description {
    pub bc: BoundaryCondition,
    pub name: String,
    pub dt: f64,
    pub duration: f64,
    pub variables: Vec<Variable>,
    /// Identity of the scenario text, the condition and this flexarm.
    pub guid: String,
}

impl Description {
    /// Value references of the variables of `causality`.
    pub fn of(&self, causality: Causality) -> impl Iterator<Item = (usize, &Variable)> {
        self.variables
            .iter()
            .enumerate()
            .filter(move |(_, v)| v.causality == causality)
    }
}

/// The GUID of the unit of `text` on `bc`: the importer's check that the
/// library and its description belong together.
pub fn guid(text: &str, bc: BoundaryCondition) -> String {
    let id = format!(
        "flexarm {} fmi {FMI_VERSION} {}\n{text}",
        env!("CARGO_PKG_VERSION"),
        bc.name()
    );
    let a = flexarm_setup::hash::fnv1a(flexarm_setup::hash::OFFSET, id.as_bytes());
    let b = flexarm_setup::hash::fnv1a(a, id.as_bytes());
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        a >> 32,
        (a >> 16) & 0xffff,
        a & 0xffff,
        b >> 48,
        b & 0xffff_ffff_ffff
    )
}

fn input(name: String, unit: &'static str, description: String, drive: Drive) -> Variable {
    Variable {
        name,
        causality: Causality::Input,
        unit,
        description,
        start: 0.0,
        min: f64::NEG_INFINITY,
        max: f64::INFINITY,
        allowed: "a finite number",
        drive: Some(drive),
    }
}

/// The description of the unit of scenario `s` (from `text`) on `bc`, or
/// why it cannot be one.
pub fn describe(s: &Scenario, text: &str, bc: BoundaryCondition) -> Result<Description, Refused> {
    if matches!(s.model, ModelKind::Modal { .. }) {
        return Err(Refused(
            "an FMU needs a finite element model (model = \"linear\" or \"nonlinear\"): the paper's modal tables take no input".into(),
        ));
    }
    if s.inputs
        .iter()
        .any(|i| matches!(i.waveform, Waveform::Table { .. } | Waveform::CommandTable { .. }))
    {
        return Err(Refused(
            "an FMU carries the scenario file alone, and [[input]] kind = \"csv\" reads another file: drive the FMU's input torques (or, on servo, its command_angle inputs) from the importer instead".into(),
        ));
    }
    if let Some(Law::External(e)) = s.control.as_ref().map(|c| &c.law) {
        return Err(Refused(format!(
            "an FMU cannot run the controller `{}` ([control] kind = \"{}\"): close the loop in the importer, through the FMU's inputs and outputs",
            e.describe, e.kind
        )));
    }
    let mut eng = engine::build(s, bc).map_err(|e| Refused(e.to_string()))?;
    let joints = eng.joints();
    eng.hold_torques(&vec![0.0; joints])
        .map_err(|e| Refused(format!("an FMU needs a model that takes joint torques: {e}")))?;
    let mut vars = Vec::new();
    for j in 0..joints {
        vars.push(input(
            format!("input_torque{}", j + 1),
            "N.m",
            format!(
                "torque at joint {} (link side), added to the scenario's own",
                j + 1
            ),
            Drive::Torque(j),
        ));
    }
    if bc == BoundaryCondition::Servo {
        for j in 0..joints {
            vars.push(input(
                format!("command_angle{}", j + 1),
                "rad",
                format!(
                    "servo {} commanded angle: adds servo_kp * angle to its torque",
                    j + 1
                ),
                Drive::Angle(j),
            ));
            vars.push(input(
                format!("command_rate{}", j + 1),
                "rad/s",
                format!(
                    "servo {} commanded rate: adds servo_kd * rate to its torque",
                    j + 1
                ),
                Drive::Rate(j),
            ));
        }
    }
    for (j, c) in eng.layout().columns() {
        vars.push(Variable {
            name: flexarm_core::schema::numbered(c.name, j + 1),
            causality: Causality::Output,
            unit: unit_name(c.unit),
            description: format!(
                "{} (joint {})",
                c.description.replace("link i", &format!("link {}", j + 1)),
                j + 1
            ),
            start: 0.0,
            min: f64::NEG_INFINITY,
            max: f64::INFINITY,
            allowed: "",
            drive: None,
        });
    }
    // The scenario keys an importer may set: the library layer's list.
    for t in flexarm_setup::tunable::tunables(s, bc) {
        let (min, max) = t.range();
        vars.push(Variable {
            name: t.key,
            causality: Causality::Parameter,
            unit: t.unit,
            description: t.description,
            start: t.value,
            min,
            max,
            allowed: t.bound.allowed(),
            drive: None,
        });
    }
    Ok(Description {
        bc,
        name: s.name.clone(),
        dt: s.sample_interval,
        duration: s.duration,
        variables: vars,
        guid: guid(text, bc),
    })
}

/// The schema's units in FMI's spelling (`N.m`, `m/s2`).
fn unit_name(schema: &str) -> &'static str {
    match schema {
        "rad" => "rad",
        "rad/s" => "rad/s",
        "rad/s^2" | "rad/s2" => "rad/s2",
        "m" => "m",
        "m/s" => "m/s",
        "m/s^2" | "m/s2" => "m/s2",
        "N m" | "N.m" => "N.m",
        "N m/s" => "N.m/s",
        "N m/s^2" => "N.m/s2",
        "J" => "J",
        _ => "1",
    }
}

/// Units as SI base-unit exponents (kg, m, s, rad): FMI 2.0's `BaseUnit`.
const UNITS: [(&str, [i32; 4]); 16] = [
    ("1", [0, 0, 0, 0]),
    ("rad", [0, 0, 0, 1]),
    ("rad/s", [0, 0, -1, 1]),
    ("rad/s2", [0, 0, -2, 1]),
    ("m", [0, 1, 0, 0]),
    ("m/s", [0, 1, -1, 0]),
    ("m/s2", [0, 1, -2, 0]),
    ("N.m", [1, 2, -2, 0]),
    ("N.m/s", [1, 2, -3, 0]),
    ("N.m/s2", [1, 2, -4, 0]),
    ("J", [1, 2, -2, 0]),
    ("kg", [1, 0, 0, 0]),
    ("kg.m2", [1, 2, 0, 0]),
    ("kg/m", [1, -1, 0, 0]),
    ("N.m2", [1, 3, -2, 0]),
    ("N.m/rad", [1, 2, -2, -1]),
];
const UNIT_RATE_GAIN: (&str, [i32; 4]) = ("N.m.s/rad", [1, 2, -1, -1]);

fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\t' => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// A real number as XML writes it: the shortest round-trip form.
fn real(x: f64) -> String {
    format!("{x:?}")
}

/// The unit's `modelDescription.xml` (FMI 2.0 co-simulation).
pub fn model_description(d: &Description) -> String {
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="{FMI_VERSION}" modelName="{}" guid="{}" description="{}" generationTool="flexarm {}" variableNamingConvention="flat" numberOfEventIndicators="0">"#,
        xml_escape(&d.name),
        d.guid,
        xml_escape(&format!(
            "flexarm: {} finite element arm, {} condition, sampled every {} s",
            d.name,
            d.bc.name(),
            real(d.dt)
        )),
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>"#
    );
    let _ = writeln!(x, "  <UnitDefinitions>");
    for (name, [kg, m, s, rad]) in UNITS.iter().copied().chain([UNIT_RATE_GAIN]) {
        let mut base = String::new();
        for (k, e) in [("kg", kg), ("m", m), ("s", s), ("rad", rad)] {
            if e != 0 {
                let _ = write!(base, r#" {k}="{e}""#);
            }
        }
        let _ = writeln!(
            x,
            r#"    <Unit name="{}"><BaseUnit{base}/></Unit>"#,
            xml_escape(name)
        );
    }
    let _ = writeln!(x, "  </UnitDefinitions>");
    let _ = writeln!(
        x,
        r#"  <DefaultExperiment startTime="0.0" stopTime="{}" stepSize="{}"/>"#,
        real(d.duration),
        real(d.dt)
    );
    let _ = writeln!(x, "  <ModelVariables>");
    for (i, v) in d.variables.iter().enumerate() {
        let (causality, variability, initial) = match v.causality {
            Causality::Input => ("input", "continuous", ""),
            Causality::Output => ("output", "continuous", ""),
            Causality::Parameter => ("parameter", "fixed", r#" initial="exact""#),
        };
        let _ = writeln!(
            x,
            r#"    <ScalarVariable name="{}" valueReference="{i}" description="{}" causality="{causality}" variability="{variability}"{initial}>"#,
            xml_escape(&v.name),
            xml_escape(&v.description)
        );
        let mut attrs = format!(r#" unit="{}""#, xml_escape(v.unit));
        if v.causality != Causality::Output {
            let _ = write!(attrs, r#" start="{}""#, real(v.start));
        }
        if v.min.is_finite() {
            let _ = write!(attrs, r#" min="{}""#, real(v.min));
        }
        if v.max.is_finite() {
            let _ = write!(attrs, r#" max="{}""#, real(v.max));
        }
        let _ = writeln!(x, "      <Real{attrs}/>");
        let _ = writeln!(x, "    </ScalarVariable>");
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    let _ = writeln!(x, "    <Outputs>");
    for (i, _) in d.of(Causality::Output) {
        let _ = writeln!(x, r#"      <Unknown index="{}"/>"#, i + 1);
    }
    let _ = writeln!(x, "    </Outputs>");
    let _ = writeln!(x, "    <InitialUnknowns>");
    for (i, _) in d.of(Causality::Output) {
        let _ = writeln!(x, r#"      <Unknown index="{}"/>"#, i + 1);
    }
    let _ = writeln!(x, "    </InitialUnknowns>");
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}
