//! What a learning state is checked against: the digests of the scenario's sections a run's
//! learning depends on (so a refusal can say which section changed), the scenario fingerprint
//! made of them, and the digest of the state's own contents (so a state edited by hand is
//! refused instead of learned from).
//!
//! **What the learning depends on** (each a section, named as in the scenario file):
//!
//! | section | what it holds |
//! |---|---|
//! | `robot` | the `[robot]` table without the simulated plant's true values (`inertia`, `payload`, `masses`), and the URDF text it reads |
//! | `nominal` | what the learner believes (`[nominal]`) |
//! | `grid` | `dt` and `samples` |
//! | `reference` | the `[reference]` table and the CSV file it reads |
//! | `servo` | gains and limits (`[servo]`) |
//! | `plant.noise_sigma` | only when the run's estimator takes its measurement σ from it |
//! | `learning.linearize_along` | the trajectory the law linearizes along |
//! | `run` | this run's `[[run]]` table (law, weights, schedule, solver, constraints, estimator) without its `group` |
//!
//! **What may change** between steps without a new state: the scenario's `description`, the
//! other runs (added, removed or edited), `[monte_carlo]`, `[analysis]`, `[measurement]` (how
//! logs are read), `plant.seed`, `plant.noise_sigma` when no estimator of this run reads it,
//! `learning.trials`, `learning.first_input` (trial 0 is behind), `learning.keep_diverged`, a
//! run's `group`, and the simulated plant's true parameters.
//!
//! All digests are FNV-1a (64 bit) as 16 hex digits: a check against accidents (another
//! scenario, an edited section, a state edited by hand), not against an adversary.

use std::collections::BTreeMap;

use serde::Serialize;

use super::LearningState;
use crate::error::{Error, Result};
use crate::scenario::{ReferenceSpec, Scenario};

/// FNV-1a (64 bit), fed in pieces.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Fnv(u64);

impl Fnv {
    /// The offset basis.
    pub(crate) fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    /// Feed bytes.
    pub(crate) fn eat(&mut self, bytes: &[u8]) -> &mut Self {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self
    }

    /// Feed a length-prefixed string (so that `("ab", "c")` and `("a", "bc")` differ).
    pub(crate) fn text(&mut self, s: &str) -> &mut Self {
        self.eat(&(s.len() as u64).to_le_bytes()).eat(s.as_bytes())
    }

    /// Feed a length-prefixed list of numbers by their bit patterns.
    pub(crate) fn numbers(&mut self, v: &[f64]) -> &mut Self {
        self.eat(&(v.len() as u64).to_le_bytes());
        for x in v {
            self.eat(&x.to_bits().to_le_bytes());
        }
        self
    }

    /// The hash as 16 hex digits.
    pub(crate) fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// A value as canonical TOML under the key `value` (any serialisable type, tables included).
fn toml_of<T: Serialize>(value: &T) -> String {
    #[derive(Serialize)]
    struct Wrap<'a, T> {
        value: &'a T,
    }
    toml::to_string(&Wrap { value }).expect("scenario sections always serialise")
}

/// The digests of the sections of `scenario` that the learning of run `run` (its index)
/// depends on, by section name (see the module docs for the table and what may change).
/// Reads the URDF and a CSV reference, whose bytes are part of their sections.
pub fn learning_sections(scenario: &Scenario, run: usize) -> Result<BTreeMap<String, String>> {
    let spec = scenario.runs.get(run).ok_or(Error::ScenarioInvalid {
        field: format!("run[{run}]"),
        reason: format!("the scenario has {} runs", scenario.runs.len()),
    })?;
    let mut out = BTreeMap::new();
    let mut put = |name: &str, h: &Fnv| {
        out.insert(name.to_string(), h.hex());
    };
    // The robot's model: without the simulated plant's truth.
    let mut robot = scenario.robot.clone();
    robot.inertia = None;
    robot.payload = None;
    robot.masses = None;
    let resolved = scenario.resolve_robot()?;
    put(
        "robot",
        Fnv::new().text(&toml_of(&robot)).text(&resolved.text),
    );
    put("nominal", Fnv::new().text(&toml_of(&scenario.nominal)));
    put("grid", Fnv::new().text(&toml_of(&scenario.grid)));
    let mut reference = Fnv::new();
    reference.text(&toml_of(&scenario.reference));
    if let ReferenceSpec::Csv { file } = &scenario.reference {
        let path = scenario.resolve_path(file);
        let bytes = std::fs::read(&path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        reference.eat(&bytes);
    }
    put("reference", &reference);
    put("servo", Fnv::new().text(&toml_of(&scenario.servo)));
    if spec
        .estimator
        .as_ref()
        .is_some_and(|e| e.measurement_std.is_none())
    {
        put(
            "plant.noise_sigma",
            Fnv::new().text(&toml_of(&scenario.plant.noise_sigma)),
        );
    }
    put(
        "learning.linearize_along",
        Fnv::new().text(&toml_of(&scenario.learning.linearize_along)),
    );
    let mut run_spec = spec.clone();
    run_spec.group.clear();
    put("run", Fnv::new().text(&toml_of(&run_spec)));
    Ok(out)
}

/// The fingerprint of a run's learning: the digest of its [`learning_sections`].
pub fn sections_fingerprint(sections: &BTreeMap<String, String>) -> String {
    let mut h = Fnv::new();
    for (name, digest) in sections {
        h.text(name).text(digest);
    }
    h.hex()
}

/// The fingerprint states written before per-section digests carry (and that
/// [`LearningState::sections`] replaced): FNV-1a of the scenario's canonical TOML (without
/// `[measurement]`, which did not exist then), the URDF text and a CSV reference's bytes. A
/// state with this fingerprint and no digest of its own is one of theirs.
pub fn legacy_fingerprint(scenario: &Scenario) -> Result<String> {
    let mut without = scenario.clone();
    without.measurement = None;
    let mut h = Fnv::new();
    h.eat(&without.fingerprint_material()?);
    Ok(h.hex())
}

impl LearningState {
    /// The digest of the state's contents: every field but [`digest`](Self::digest) itself,
    /// by value (numbers by their bit patterns). [`to_toml`](Self::to_toml) writes it and
    /// [`from_toml`](Self::from_toml) checks it.
    pub fn contents_digest(&self) -> String {
        let mut h = Fnv::new();
        h.text("scenario")
            .text(&self.scenario)
            .text("fingerprint")
            .text(&self.fingerprint)
            .text("run")
            .text(&self.run)
            .text("trial")
            .eat(&(self.trial as u64).to_le_bytes())
            .text("samples")
            .eat(&(self.samples as u64).to_le_bytes())
            .text("schedule")
            .numbers(&self.schedule)
            .text("theta")
            .numbers(&self.theta)
            .text("estimator")
            .numbers(&self.estimator)
            .text("input_digest")
            .text(&self.input_digest)
            .text("input_file")
            .text(&self.input_file)
            .text("sections");
        h.eat(&(self.sections.len() as u64).to_le_bytes());
        for (name, digest) in &self.sections {
            h.text(name).text(digest);
        }
        // Issue 20 item 3: the supervisor's record, when there is one (older states unchanged).
        if let Some(s) = &self.supervisor {
            h.text("supervisor").text(&s.digest());
        }
        // Checked estimates (issue 20 item 2): hashed only when present, so that states
        // written before them keep their digest.
        if !self.theta_hat.is_empty() || self.theta_rejected || !self.estimate_check.is_empty() {
            h.text("theta_hat")
                .numbers(&self.theta_hat)
                .text("theta_rejected");
            h.eat(&[u8::from(self.theta_rejected)]);
            h.text("estimate_check").numbers(&self.estimate_check);
        }
        // A softened step's slack, hashed only when present (older states unchanged).
        if let Some(s) = &self.slack {
            h.text("slack")
                .numbers(&[s.max, s.total])
                .text(&s.kind)
                .eat(&(s.sample as u64).to_le_bytes())
                .eat(&(s.joint as u64).to_le_bytes());
        }
        h.hex()
    }

    /// Whether the state was written before states carried a digest of their contents (it
    /// loads; the next step writes one). The command line prints [`LEGACY_NOTE`] for it.
    pub fn is_legacy(&self) -> bool {
        self.digest.is_empty() && self.sections.is_empty()
    }
}

/// What `qilc step` (and Python's `Stepper`, as a warning) says about a state written before
/// states carried a digest of their own contents.
pub const LEGACY_NOTE: &str = "written by an earlier qilc, without a digest of its contents or \
     per-section digests of the scenario: loaded (its fingerprint matches the scenario); this \
     step writes both";

/// The names of the sections that differ between two section maps (present in one only, or
/// with another digest), in order.
pub(crate) fn changed_sections(
    was: &BTreeMap<String, String>,
    now: &BTreeMap<String, String>,
) -> Vec<String> {
    let mut names: Vec<&String> = was.keys().chain(now.keys()).collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .filter(|n| was.get(*n) != now.get(*n))
        .cloned()
        .collect()
}
