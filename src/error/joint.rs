//! [`JointId`]: how errors name a joint.

/// A joint (or a component of the state `[q; q̇]`) named by an error: its 0-based `index`, shown
/// 1-based in messages as `qilc inspect` and the CSV columns count, with the robot's name for it
/// where the error was raised or passed through code that knows the names
/// ([`Error::with_joint_names`]): `joint 3 (panda_joint3)`.
///
/// ```
/// use qilc::error::JointId;
/// assert_eq!(JointId::from(2).to_string(), "3");
/// assert_eq!(JointId::named(2, "panda_joint3").to_string(), "3 (panda_joint3)");
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct JointId {
    /// The 0-based index (of the joint, or of the state component).
    pub index: usize,
    /// The robot's name for it, where known.
    pub name: Option<String>,
}

impl JointId {
    /// A joint with its name.
    pub fn named(index: usize, name: impl Into<String>) -> Self {
        Self {
            index,
            name: Some(name.into()),
        }
    }

    /// The 1-based number messages show.
    pub fn number(&self) -> usize {
        self.index + 1
    }

    /// Fill in the name from the robot's joint names, if it has none yet: index `j < NQ` is
    /// joint `j`, `NQ ≤ j < 2·NQ` the velocity of joint `j − NQ` (a state component).
    pub(super) fn fill(&mut self, names: &[String]) {
        if self.name.is_some() || names.is_empty() {
            return;
        }
        let n = names.len();
        self.name = match self.index {
            j if j < n => Some(names[j].clone()),
            j if j < 2 * n => Some(format!("{} velocity", names[j - n])),
            _ => None,
        };
    }
}

impl From<usize> for JointId {
    fn from(index: usize) -> Self {
        Self { index, name: None }
    }
}

impl std::fmt::Display for JointId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.name {
            Some(name) => write!(f, "{} ({name})", self.number()),
            None => write!(f, "{}", self.number()),
        }
    }
}
