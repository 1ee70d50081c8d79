//! The scenario's robot: the paper arm, or a serial chain from a URDF (a file next to the
//! scenario, or one of the robots shipped in the binary), and the true and nominal models built
//! from it with the scenario's θ.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::Scenario;
use crate::error::{Error, Result};
use crate::model::TwoLinkArm;
use crate::model::serial::{ParsedUrdf, Payload, SerialChain};
pub use crate::robot::Models;
use crate::robot::{Family, ModelSource};
use serde::{Deserialize, Serialize};

/// The robot: either the paper's 2-link arm (`m`, `l1`, `lc`, `inertia`, `g`) or a serial
/// chain from a URDF (`urdf` — a file relative to the scenario file — or `robot`, one of the
/// shipped robots `two_link`, `panda`, `ur5`, `so101`, with `root`, `tip` and the θ selection
/// `parameters`). The fields of one kind exclude those of the other.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Paper arm: link masses (kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m: Option<[f64; 2]>,
    /// Paper arm: length of link 1 (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l1: Option<f64>,
    /// Paper arm: centre-of-mass distances (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lc: Option<[f64; 2]>,
    /// Paper arm: true inertias `[I1, I2]` (kg·m²), the parameters θ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 2]>,
    /// Paper arm: gravity (m/s²).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g: Option<f64>,
    /// A shipped robot by name (built into the binary): `two_link`, `panda`, `ur5`, `so101`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// A URDF file, relative to the scenario file's directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<String>,
    /// Root link of the chain (default for shipped robots: theirs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub root: Option<String>,
    /// Tip link of the chain (default for shipped robots: theirs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<String>,
    /// The uncertain parameters θ of a URDF robot: one kind (`"payload"`) or a list
    /// (`["payload", "armature", "viscous", "coulomb"]`), concatenated in that order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameters: Option<ParameterSelection>,
    /// The true payload on the tip (with `parameters = "payload"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload: Option<PayloadSpec>,
    /// The true masses of the moving bodies (with `parameters = "link_masses"`; default: the
    /// URDF's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masses: Option<Vec<f64>>,
    /// Per-joint armature (reflected rotor inertia, kg·m²) added to M's diagonal: the truth
    /// when `"armature"` is in `parameters` (default 0), else known to the model and the plant
    /// alike.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub armature: Option<Vec<f64>>,
    /// Per-joint viscous friction `b` (N·m·s/rad), overriding the URDF's `damping`: the truth
    /// when `"viscous"` is in `parameters`, else known to both.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscous: Option<Vec<f64>>,
    /// Per-joint Coulomb friction `f_c` (N·m), overriding the URDF's `friction`: the truth
    /// when `"coulomb"` is in `parameters`, else known to both.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coulomb: Option<Vec<f64>>,
    /// Gravity in the root frame (m/s², default `[0, 0, −9.81]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
}

/// A kind of uncertain parameters of a URDF robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParameterKind {
    /// A payload on the tip link: θ = `[m, m c_x, m c_y, m c_z]` (tip frame), log mass.
    Payload,
    /// Each moving body's mass (its inertia scaled with it), log masses.
    LinkMasses,
    /// Each joint's armature (`armature_<joint>`), log coordinates.
    Armature,
    /// Each joint's viscous friction (`viscous_<joint>`), log coordinates.
    Viscous,
    /// Each joint's Coulomb friction (`coulomb_<joint>`), log coordinates.
    Coulomb,
}

impl ParameterKind {
    /// The name scenario files use.
    pub fn name(self) -> &'static str {
        match self {
            ParameterKind::Payload => "payload",
            ParameterKind::LinkMasses => "link_masses",
            ParameterKind::Armature => "armature",
            ParameterKind::Viscous => "viscous",
            ParameterKind::Coulomb => "coulomb",
        }
    }
}

/// The uncertain parameters θ of a URDF robot: one kind, or several concatenated in order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ParameterSelection {
    /// One kind (`parameters = "payload"`).
    One(ParameterKind),
    /// Several (`parameters = ["payload", "armature"]`), each at most once.
    Several(Vec<ParameterKind>),
}

impl ParameterSelection {
    /// The kinds, in θ's order.
    pub fn kinds(&self) -> &[ParameterKind] {
        match self {
            ParameterSelection::One(k) => std::slice::from_ref(k),
            ParameterSelection::Several(v) => v,
        }
    }

    /// Whether `kind` is selected.
    pub fn contains(&self, kind: ParameterKind) -> bool {
        self.kinds().contains(&kind)
    }

    /// The names, comma separated (for messages).
    pub fn names(&self) -> String {
        self.kinds()
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl From<ParameterKind> for ParameterSelection {
    fn from(kind: ParameterKind) -> Self {
        ParameterSelection::One(kind)
    }
}

/// A payload: mass, centre of mass (tip link frame) and optional rotational inertia about it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadSpec {
    /// Mass (kg, > 0).
    pub mass: f64,
    /// Centre of mass in the tip link's frame (m).
    pub com: [f64; 3],
    /// Rotational inertia about the centre of mass (kg·m², tip frame); none: a point mass.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[[f64; 3]; 3]>,
}

/// What the learner believes: the paper arm's `inertia`, or a URDF robot's `payload` or
/// `masses`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalSpec {
    /// Paper arm: nominal inertias `[I1, I2]` (kg·m²).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 2]>,
    /// URDF robot with `parameters = "payload"`: the believed payload.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload: Option<PayloadSpec>,
    /// URDF robot with `parameters = "link_masses"`: the believed masses (default: the URDF's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masses: Option<Vec<f64>>,
    /// With `"armature"` in `parameters`: the believed armature per joint (required).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub armature: Option<Vec<f64>>,
    /// With `"viscous"` in `parameters`: the believed viscous friction per joint (required).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscous: Option<Vec<f64>>,
    /// With `"coulomb"` in `parameters`: the believed Coulomb friction per joint (required).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coulomb: Option<Vec<f64>>,
}

/// A robot shipped with qilc: name, URDF text, default root and tip.
pub struct Builtin {
    /// The name scenarios use (`robot = "panda"`).
    pub name: &'static str,
    /// The URDF (the file under `robots/`).
    pub urdf: &'static str,
    /// Default root link.
    pub root: &'static str,
    /// Default tip link.
    pub tip: &'static str,
}

/// The shipped robots (`robots/*.urdf`, built into the binary).
pub const BUILTIN_ROBOTS: &[Builtin] = &[
    Builtin {
        name: "two_link",
        urdf: include_str!("../../robots/two_link.urdf"),
        root: "world",
        tip: "link2",
    },
    Builtin {
        name: "panda",
        urdf: include_str!("../../robots/panda.urdf"),
        root: "panda_link0",
        tip: "panda_link8",
    },
    Builtin {
        name: "ur5",
        urdf: include_str!("../../robots/ur5.urdf"),
        root: "base_link",
        tip: "ee_link",
    },
    Builtin {
        name: "so101",
        urdf: include_str!("../../robots/so101.urdf"),
        root: "base_link",
        tip: "gripper_link",
    },
];

/// Which model family a scenario's robot is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RobotKind {
    /// The paper's 2-link arm (`TwoLinkArm`, θ = `[I1, I2]`).
    PaperArm,
    /// A URDF chain with this θ selection.
    Urdf(ParameterSelection),
}

/// The robot of a scenario, resolved: its kind, joint count, and for URDF robots the text and
/// its parse.
#[derive(Debug, Clone)]
pub struct ResolvedRobot {
    /// Model family.
    pub kind: RobotKind,
    /// Actuated joints.
    pub nq: usize,
    /// URDF text (empty for the paper arm).
    pub text: Cow<'static, str>,
    /// The parsed URDF (none for the paper arm).
    pub parsed: Option<Arc<ParsedUrdf>>,
    /// The file (or `robot:<name>`) the text came from.
    pub file: String,
    /// Root link.
    pub root: String,
    /// Tip link.
    pub tip: String,
}

/// The scenario's resolved robot, kept so that its URDF is read and parsed once however many
/// times the scenario is checked, run, analysed or stepped. Keyed on what resolving reads (the
/// `[robot]` table and the base directory): a changed `[robot]` resolves again. Never part of
/// a scenario's equality, text or fingerprint.
#[derive(Default)]
pub struct RobotCache(Mutex<Option<CachedRobot>>);

/// The `[robot]` table and base directory a robot was resolved from, and the result.
type CachedRobot = (RobotSpec, Option<PathBuf>, Arc<ResolvedRobot>);

impl Clone for RobotCache {
    fn clone(&self) -> Self {
        let inner = self.0.lock().map(|g| g.clone()).unwrap_or(None);
        Self(Mutex::new(inner))
    }
}

impl PartialEq for RobotCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for RobotCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RobotCache")
    }
}

/// The robot's name for joint `j` (0-based), for messages.
fn joint_name(names: &[String], j: usize) -> &str {
    names.get(j).map_or("?", String::as_str)
}

fn invalid(field: &str, reason: impl Into<String>) -> Error {
    Error::ScenarioInvalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// `[f64; N]` from a per-joint list, naming the field when the length is wrong.
pub(crate) fn per_joint<const N: usize>(field: &str, v: &[f64]) -> Result<[f64; N]> {
    v.try_into().map_err(|_| {
        invalid(
            field,
            format!("has {} values; it needs one per joint ({N})", v.len()),
        )
    })
}

impl Scenario {
    /// Resolve the robot: which kind, how many joints, the URDF text and its parse (read once
    /// per scenario value and kept, see [`RobotCache`]). Errors name the field.
    pub fn resolve_robot(&self) -> Result<Arc<ResolvedRobot>> {
        let mut cache = self
            .robot_cache
            .0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some((spec, dir, robot)) = cache.as_ref()
            && *spec == self.robot
            && *dir == self.base_dir
        {
            return Ok(robot.clone());
        }
        let robot = Arc::new(self.resolve_robot_uncached()?);
        *cache = Some((self.robot.clone(), self.base_dir.clone(), robot.clone()));
        Ok(robot)
    }

    fn resolve_robot_uncached(&self) -> Result<ResolvedRobot> {
        let r = &self.robot;
        let paper = [
            ("robot.m", r.m.is_some()),
            ("robot.l1", r.l1.is_some()),
            ("robot.lc", r.lc.is_some()),
            ("robot.inertia", r.inertia.is_some()),
            ("robot.g", r.g.is_some()),
        ];
        let urdf_fields = [
            ("robot.root", r.root.is_some()),
            ("robot.tip", r.tip.is_some()),
            ("robot.parameters", r.parameters.is_some()),
            ("robot.payload", r.payload.is_some()),
            ("robot.masses", r.masses.is_some()),
            ("robot.armature", r.armature.is_some()),
            ("robot.viscous", r.viscous.is_some()),
            ("robot.coulomb", r.coulomb.is_some()),
            ("robot.gravity", r.gravity.is_some()),
        ];
        let (text, file, root, tip) = match (&r.robot, &r.urdf) {
            (None, None) => {
                if let Some((f, _)) = paper.iter().find(|(_, set)| !set) {
                    return Err(invalid(
                        f,
                        "missing: the paper arm needs m, l1, lc, inertia and g (or give `urdf` or `robot` for a URDF robot)",
                    ));
                }
                if let Some((f, _)) = urdf_fields.iter().find(|(_, set)| *set) {
                    return Err(invalid(f, "only for URDF robots (`urdf` or `robot`)"));
                }
                return Ok(ResolvedRobot {
                    kind: RobotKind::PaperArm,
                    nq: 2,
                    text: Cow::Borrowed(""),
                    parsed: None,
                    file: String::new(),
                    root: String::new(),
                    tip: String::new(),
                });
            }
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "robot.urdf",
                    "give either `urdf` (a file) or `robot` (a shipped robot), not both",
                ));
            }
            (Some(name), None) => {
                let b = BUILTIN_ROBOTS
                    .iter()
                    .find(|b| b.name == name)
                    .ok_or_else(|| {
                        let names: Vec<&str> = BUILTIN_ROBOTS.iter().map(|b| b.name).collect();
                        invalid(
                            "robot.robot",
                            format!("no shipped robot `{name}`; shipped: {}", names.join(", ")),
                        )
                    })?;
                (
                    Cow::Borrowed(b.urdf),
                    format!("robot:{name}"),
                    r.root.clone().unwrap_or_else(|| b.root.into()),
                    r.tip.clone().unwrap_or_else(|| b.tip.into()),
                )
            }
            (None, Some(path)) => {
                let full = self.resolve_path(path);
                let text = std::fs::read_to_string(&full).map_err(|e| Error::Io {
                    path: full.display().to_string(),
                    reason: e.to_string(),
                })?;
                let (root, tip) = match (&r.root, &r.tip) {
                    (Some(a), Some(b)) => (a.clone(), b.clone()),
                    _ => {
                        return Err(invalid(
                            "robot.root",
                            "a URDF file needs `root` and `tip` (the chain's end links)",
                        ));
                    }
                };
                (Cow::Owned(text), full.display().to_string(), root, tip)
            }
        };
        if let Some((f, _)) = paper.iter().find(|(_, set)| *set) {
            return Err(invalid(
                f,
                "only for the paper arm (not with `urdf`/`robot`)",
            ));
        }
        let parameters = r.parameters.clone().ok_or_else(|| {
            invalid(
                "robot.parameters",
                "missing: choose the uncertain parameters θ (\"payload\", \"link_masses\", or a list of those and \"armature\", \"viscous\", \"coulomb\")",
            )
        })?;
        let kinds = parameters.kinds();
        if kinds.is_empty() {
            return Err(invalid(
                "robot.parameters",
                "is empty: choose at least one kind",
            ));
        }
        if let Some(k) = kinds
            .iter()
            .enumerate()
            .find_map(|(i, k)| kinds[..i].contains(k).then_some(k))
        {
            return Err(invalid(
                "robot.parameters",
                format!("`{}` is listed twice", k.name()),
            ));
        }
        let parsed = ParsedUrdf::parse(&text, &file)?;
        let nq = parsed.joint_count(&root, &tip)?;
        Ok(ResolvedRobot {
            kind: RobotKind::Urdf(parameters),
            nq,
            text,
            parsed: Some(Arc::new(parsed)),
            file,
            root,
            tip,
        })
    }

    /// A path from the scenario file (relative to its directory, when known).
    pub fn resolve_path(&self, path: &str) -> std::path::PathBuf {
        let p = Path::new(path);
        match &self.base_dir {
            Some(dir) if p.is_relative() => dir.join(p),
            _ => p.to_path_buf(),
        }
    }

    /// The paper arm's true and nominal models.
    pub(crate) fn paper_models(&self) -> Result<Models<TwoLinkArm, 2>> {
        let r = &self.robot;
        let missing = |f: &str| invalid(f, "missing");
        let truth = TwoLinkArm {
            m: r.m.ok_or_else(|| missing("robot.m"))?,
            l1: r.l1.ok_or_else(|| missing("robot.l1"))?,
            lc: r.lc.ok_or_else(|| missing("robot.lc"))?,
            inertia: r.inertia.ok_or_else(|| missing("robot.inertia"))?,
            g: r.g.ok_or_else(|| missing("robot.g"))?,
        };
        for (field, vals) in [
            ("robot.m", &truth.m[..]),
            ("robot.lc", &truth.lc[..]),
            ("robot.inertia", &truth.inertia[..]),
            ("robot.l1", &[truth.l1][..]),
        ] {
            for &v in vals {
                crate::error::positive("value", v).map_err(|e| invalid(field, e.to_string()))?;
            }
        }
        crate::error::non_negative("g", truth.g).map_err(|e| invalid("robot.g", e.to_string()))?;
        let n = &self.nominal;
        if n.payload.is_some()
            || n.masses.is_some()
            || n.armature.is_some()
            || n.viscous.is_some()
            || n.coulomb.is_some()
        {
            return Err(invalid(
                "nominal",
                "the paper arm's nominal model is `inertia = [I1, I2]`",
            ));
        }
        let nominal_inertia = self.nominal.inertia.ok_or_else(|| {
            invalid(
                "nominal.inertia",
                "missing: the paper arm's believed [I1, I2]",
            )
        })?;
        for v in nominal_inertia {
            crate::error::positive("inertia", v)
                .map_err(|e| invalid("nominal.inertia", e.to_string()))?;
        }
        Ok(Models {
            truth,
            nominal: truth.with_inertias(nominal_inertia),
            limits: None,
            joint_names: vec!["joint1".into(), "joint2".into()],
        })
    }

    /// A URDF robot's true and nominal chains with `NP` parameters.
    pub(crate) fn urdf_models<const NQ: usize>(
        &self,
        robot: &ResolvedRobot,
    ) -> Result<Models<SerialChain<NQ>, NQ>> {
        let r = &self.robot;
        let parsed = robot
            .parsed
            .as_ref()
            .ok_or_else(|| invalid("robot", "not a URDF robot"))?;
        let mut chain = SerialChain::<NQ>::from_parsed(parsed, &robot.root, &robot.tip)?;
        if let Some(g) = r.gravity {
            chain = chain
                .with_gravity(g)
                .map_err(|e| invalid("robot.gravity", e.to_string()))?;
        }
        let RobotKind::Urdf(selection) = &robot.kind else {
            return Err(invalid("robot", "not a URDF robot"));
        };
        let limits = *chain.limits();
        let joint_names: Vec<String> = chain.joint_names().iter().map(|s| s.to_string()).collect();
        // The motor terms: a selected kind's `[robot]` value is the truth and its `[nominal]`
        // value (required) the belief; an unselected kind's `[robot]` value is known to both.
        let mut truth = chain.clone();
        let mut nominal = chain;
        type Setter<const N: usize> = fn(SerialChain<N>, [f64; N]) -> Result<SerialChain<N>>;
        // (kind, field name, the truth's values, the belief's values, how to set them).
        type MotorField<'a, const N: usize> = (
            ParameterKind,
            &'a str,
            &'a Option<Vec<f64>>,
            &'a Option<Vec<f64>>,
            Setter<N>,
        );
        let motor: [MotorField<'_, NQ>; 3] = [
            (
                ParameterKind::Armature,
                "armature",
                &r.armature,
                &self.nominal.armature,
                |c, v| c.with_armature(v),
            ),
            (
                ParameterKind::Viscous,
                "viscous",
                &r.viscous,
                &self.nominal.viscous,
                |c, v| {
                    let (_, fc) = c.friction();
                    c.with_friction(v, fc.into())
                },
            ),
            (
                ParameterKind::Coulomb,
                "coulomb",
                &r.coulomb,
                &self.nominal.coulomb,
                |c, v| {
                    let (b, _) = c.friction();
                    c.with_friction(b.into(), v)
                },
            ),
        ];
        for (kind, name, given, believed, set) in motor {
            let field = format!("robot.{name}");
            let nominal_field = format!("nominal.{name}");
            let values = |f: &str, v: &[f64]| -> Result<[f64; NQ]> {
                let v = per_joint::<NQ>(f, v)?;
                crate::error::per_component(
                    kind.name(),
                    false,
                    v.iter(),
                    crate::error::non_negative,
                )
                .map_err(crate::scenario::law::invalid(f))?;
                Ok(v)
            };
            if let Some(v) = given {
                let v = values(&field, v)?;
                truth = set(truth, v)?;
                if !selection.contains(kind) {
                    nominal = set(nominal, v)?;
                }
            }
            match (selection.contains(kind), believed) {
                (true, Some(v)) => {
                    let v = values(&nominal_field, v)?;
                    if let Some(j) = v.iter().position(|&x| x <= 0.0) {
                        return Err(invalid(
                            &nominal_field,
                            format!(
                                "joint {} ({}): {} must be > 0 (the estimators work in log coordinates)",
                                j + 1,
                                joint_name(&joint_names, j),
                                v[j]
                            ),
                        ));
                    }
                    nominal = set(nominal, v)?;
                }
                (true, None) => {
                    return Err(invalid(
                        &nominal_field,
                        format!(
                            "missing: \"{name}\" is in robot.parameters, so the learner's belief is needed (one value > 0 per joint)"
                        ),
                    ));
                }
                (false, Some(_)) => {
                    return Err(invalid(
                        &nominal_field,
                        format!(
                            "only with \"{name}\" in robot.parameters (else `robot.{name}` is known to the model and the plant alike)"
                        ),
                    ));
                }
                (false, None) => {}
            }
        }
        let payload = |field: &str, p: &Option<PayloadSpec>| -> Result<Payload> {
            let p = p.ok_or_else(|| {
                invalid(field, "missing: \"payload\" in robot.parameters needs it")
            })?;
            let out = Payload {
                mass: p.mass,
                com: p.com,
                inertia: p.inertia.unwrap_or([[0.0; 3]; 3]),
            };
            if !(p.mass.is_finite() && p.mass > 0.0) {
                return Err(invalid(
                    field,
                    format!("mass {} must be finite and > 0", p.mass),
                ));
            }
            // A payload is held at the tip: its centre of mass metres away is a unit mistake
            // (mm for m) that would otherwise surface as the servo or the simulation failing.
            let reach = p.com.iter().map(|c| c * c).sum::<f64>().sqrt();
            if !(reach.is_finite() && reach <= 10.0) {
                return Err(invalid(
                    &format!("{field}.com"),
                    format!(
                        "{:?} m is {reach} m from the tip link's origin: a payload's centre of \
                         mass must be finite and within 10 m of it (in metres, not mm)",
                        p.com
                    ),
                ));
            }
            Ok(out)
        };
        let with_payload = selection.contains(ParameterKind::Payload);
        let with_masses = selection.contains(ParameterKind::LinkMasses);
        for (set, field, rule) in [
            (
                !with_payload && (r.payload.is_some() || self.nominal.payload.is_some()),
                "robot.payload",
                "only with \"payload\" in robot.parameters",
            ),
            (
                !with_masses && (r.masses.is_some() || self.nominal.masses.is_some()),
                "robot.masses",
                "only with \"link_masses\" in robot.parameters",
            ),
        ] {
            if set {
                return Err(invalid(field, rule));
            }
        }
        // θ in the selection's order, for the truth and the belief.
        let select = |payload_spec: Option<Payload>| -> crate::model::serial::Parameters {
            use crate::model::serial::Parameters as P;
            P::Several(
                selection
                    .kinds()
                    .iter()
                    .map(|k| match k {
                        ParameterKind::Payload => P::Payload(payload_spec.expect("checked above")),
                        ParameterKind::LinkMasses => P::LinkMasses,
                        ParameterKind::Armature => P::Armature,
                        ParameterKind::Viscous => P::Viscous,
                        ParameterKind::Coulomb => P::Coulomb,
                    })
                    .collect(),
            )
        };
        let (truth_payload, nominal_payload) = if with_payload {
            (
                Some(payload("robot.payload", &r.payload)?),
                Some(payload("nominal.payload", &self.nominal.payload)?),
            )
        } else {
            (None, None)
        };
        let mut truth = truth.with_parameters(select(truth_payload))?;
        let mut nominal = nominal.with_parameters(select(nominal_payload))?;
        if with_masses {
            // The link-mass block of θ: NQ entries after the kinds before it.
            let offset: usize = selection
                .kinds()
                .iter()
                .take_while(|k| **k != ParameterKind::LinkMasses)
                .map(|k| if *k == ParameterKind::Payload { 4 } else { NQ })
                .sum();
            for (chain, field, m) in [
                (&mut truth, "robot.masses", &r.masses),
                (&mut nominal, "nominal.masses", &self.nominal.masses),
            ] {
                if let Some(m) = m {
                    let m = per_joint::<NQ>(field, m)?;
                    let mut theta = chain.theta().to_vec();
                    theta[offset..offset + NQ].copy_from_slice(&m);
                    *chain = chain
                        .clone()
                        .with_theta(&theta)
                        .map_err(|e| invalid(field, e.to_string()))?;
                }
            }
        }
        if self.nominal.inertia.is_some() {
            return Err(invalid("nominal.inertia", "only for the paper arm"));
        }
        Ok(Models {
            truth,
            nominal,
            limits: Some(limits),
            joint_names,
        })
    }
}

impl ModelSource for Scenario {
    fn family(&self) -> Result<Family> {
        let robot = self.resolve_robot()?;
        Ok(match &robot.kind {
            RobotKind::PaperArm => Family::PaperArm,
            RobotKind::Urdf(_) => Family::Chain { joints: robot.nq },
        })
    }

    fn paper_models(&self) -> Result<Models<TwoLinkArm, 2>> {
        Scenario::paper_models(self)
    }

    fn chain_models<const NQ: usize>(&self) -> Result<Models<SerialChain<NQ>, NQ>> {
        self.urdf_models::<NQ>(&*self.resolve_robot()?)
    }
}
