//! The bindings' object-safe model layer: one [`Dyn`] interface for a robot of any size.
//!
//! The library's models are const-generic (`SerialChain<NQ>`, `TwoLinkArm`); Python needs one
//! `Robot` type whatever the size. A Python robot spec is a [`RobotSource`] (the paper arm, or
//! a parsed URDF chain with its θ selection), a [`qilc::robot::ModelSource`]; the library's
//! [`dispatch`] — the one table of supported sizes — builds its typed model at the robot's
//! joint count and hands it to [`Erase`], which wraps it as a [`Typed`] behind `Arc<dyn Dyn>`.
//! Everything after that (dynamics, the step map and its linearization) goes through [`Dyn`]
//! on flat C-order slices, converted back to static sizes inside [`Typed`].

use std::any::Any;
use std::sync::Arc;

use qilc::discrete::StepMap;
use qilc::model::serial::{Frame, IkSettings, Parameters, ParsedUrdf, Pose, SerialChain, TaskMask};
use qilc::model::{Manipulator, TwoLinkArm};
use qilc::robot::{Family, ModelSource, ModelTask, Models, dispatch};

use crate::arrays::{flat, flat_rows, samples, sv};
use crate::reference::RefData;
use crate::servo::ServoData;

/// Which parameters θ a URDF chain exposes (`None`: θ empty).
pub(crate) type Theta = Option<Parameters>;

/// A URDF robot as the constructors gather it, before it is parsed.
pub(crate) struct UrdfSpec {
    pub text: String,
    /// The file (or `robot:NAME`) errors name.
    pub file: String,
    pub root: String,
    pub tip: String,
    pub gravity: Option<[f64; 3]>,
    /// One value per joint (checked once the joint count is known).
    pub armature: Option<Vec<f64>>,
    pub theta: Theta,
}

/// A URDF chain as Python describes it, its text parsed once.
pub(crate) struct UrdfChain {
    parsed: ParsedUrdf,
    joints: usize,
    root: String,
    tip: String,
    gravity: Option<[f64; 3]>,
    armature: Option<Vec<f64>>,
    theta: Theta,
}

impl UrdfChain {
    /// Parse the text and find the chain `root` → `tip`; the armature, when given, must have
    /// one value per joint of that chain.
    pub(crate) fn parse(spec: UrdfSpec) -> qilc::Result<Self> {
        let parsed = ParsedUrdf::parse(&spec.text, &spec.file)?;
        let joints = parsed.joint_count(&spec.root, &spec.tip)?;
        if let Some(a) = &spec.armature
            && a.len() != joints
        {
            return Err(qilc::Error::LengthMismatch {
                what: "armature (one value per joint)",
                expected: joints,
                found: a.len(),
            });
        }
        Ok(Self {
            parsed,
            joints,
            root: spec.root,
            tip: spec.tip,
            gravity: spec.gravity,
            armature: spec.armature,
            theta: spec.theta,
        })
    }
}

/// A Python robot spec, as the library's robot boundary takes it.
pub(crate) enum RobotSource {
    /// The paper's 2-link arm with these constants.
    Paper(TwoLinkArm),
    /// A serial chain from a URDF (its parse is large: boxed).
    Urdf(Box<UrdfChain>),
}

impl ModelSource for RobotSource {
    fn family(&self) -> qilc::Result<Family> {
        Ok(match self {
            RobotSource::Paper(_) => Family::PaperArm,
            RobotSource::Urdf(u) => Family::Chain { joints: u.joints },
        })
    }

    fn paper_models(&self) -> qilc::Result<Models<TwoLinkArm, 2>> {
        match self {
            RobotSource::Paper(arm) => Ok(Models::paper(*arm)),
            RobotSource::Urdf(_) => Err(qilc::Error::InvalidParameter {
                name: "robot family",
                value: 0.0,
                reason: "this robot is a URDF chain, not the paper's 2-link arm",
            }),
        }
    }

    fn chain_models<const NQ: usize>(&self) -> qilc::Result<Models<SerialChain<NQ>, NQ>> {
        let RobotSource::Urdf(u) = self else {
            return Err(qilc::Error::InvalidParameter {
                name: "robot family",
                value: 0.0,
                reason: "this robot is the paper's 2-link arm, not a URDF chain",
            });
        };
        let mut chain = SerialChain::<NQ>::from_parsed(&u.parsed, &u.root, &u.tip)?;
        if let Some(g) = u.gravity {
            chain = chain.with_gravity(g)?;
        }
        if let Some(a) = &u.armature {
            // One value per joint, checked in `UrdfChain::parse`.
            chain = chain.with_armature(sv::<NQ>(a).into())?;
        }
        let chain = match &u.theta {
            None => chain,
            Some(p) => chain.with_parameters(p.clone())?,
        };
        Models::single(chain)
    }
}

/// Build the robot's model once, at its size, behind the object-safe interface.
pub(crate) fn build(source: &RobotSource) -> qilc::Result<Arc<dyn Dyn>> {
    dispatch(source, Erase)
}

/// What a model tells beyond its dynamics: joint names, limits, a one-line description.
pub(crate) struct About {
    pub joint_names: Vec<String>,
    /// `[lower, upper, velocity, effort]` per joint (±∞ where there is none).
    pub limits: [Vec<f64>; 4],
    pub description: String,
}

impl About {
    fn of<M: 'static, const NQ: usize>(models: &Models<M, NQ>) -> Self {
        let v = |x: &nalgebra::SVector<f64, NQ>| x.iter().copied().collect::<Vec<f64>>();
        let inf = f64::INFINITY;
        let limits = match &models.limits {
            Some(l) => [v(&l.lower), v(&l.upper), v(&l.velocity), v(&l.effort)],
            None => [vec![-inf; NQ], vec![inf; NQ], vec![inf; NQ], vec![inf; NQ]],
        };
        let model: &dyn Any = &models.nominal;
        let description = if let Some(chain) = model.downcast_ref::<SerialChain<NQ>>() {
            let info = chain.info();
            format!("`{}` from {}", info.robot, info.file)
        } else if model.is::<TwoLinkArm>() {
            "the paper's 2-link arm".into()
        } else {
            format!("a {NQ}-joint model")
        };
        Self {
            joint_names: models.joint_names.clone(),
            limits,
            description,
        }
    }
}

/// A model of any size behind one object-safe interface (slices in C order, lengths checked
/// by the caller).
pub(crate) trait Dyn: Send + Sync {
    fn nq(&self) -> usize;
    fn theta(&self) -> Vec<f64>;
    fn parameter_names(&self) -> Vec<String>;
    fn positive(&self) -> Vec<bool>;
    fn about(&self) -> &About;
    fn mass_matrix(&self, q: &[f64], theta: &[f64]) -> Vec<f64>;
    fn bias(&self, q: &[f64], qd: &[f64], theta: &[f64]) -> Vec<f64>;
    fn gravity(&self, q: &[f64], theta: &[f64]) -> Vec<f64>;
    fn forward_dynamics(&self, q: &[f64], qd: &[f64], tau: &[f64], theta: &[f64]) -> Vec<f64>;
    fn inverse_dynamics(&self, q: &[f64], qd: &[f64], qdd: &[f64], theta: &[f64]) -> Vec<f64>;
    /// `(A, B)` row-major, `(N, nx, nx)` and `(N, nx, nq)`.
    fn linearize(
        &self,
        servo: &ServoData,
        reference: &RefData,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)>;
    /// `(states x(0..=N), torques τ(0..N−1))`, row-major.
    fn simulate(
        &self,
        servo: &ServoData,
        reference: &RefData,
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)>;
    /// The link frame `name` of a URDF chain (errors: the paper arm, an unknown link).
    fn frame(&self, name: &str) -> qilc::Result<Frame>;
    /// The frame's 4 × 4 homogeneous pose at `q`, row-major (`frame` from [`Dyn::frame`]).
    fn frame_pose(&self, frame: &Frame, q: &[f64]) -> Vec<f64>;
    /// The frame's Jacobian at `q`, 6 × nq row-major, rows `[v; ω]`.
    fn frame_jacobian(&self, frame: &Frame, q: &[f64]) -> Vec<f64>;
    /// Joint positions putting `frame` at the pose `target` (4 × 4 row-major) from `q0`.
    fn inverse_kinematics(
        &self,
        frame: &Frame,
        target: &[f64],
        q0: &[f64],
        mask: Option<TaskMask>,
    ) -> qilc::Result<Vec<f64>>;
    /// `x(t+1) = F(x, u, t; θ)`.
    fn step_map(
        &self,
        servo: &ServoData,
        reference: &RefData,
        t: usize,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<Vec<f64>>;
}

/// The task [`dispatch`] runs at the robot's size: wrap its (nominal) model as a [`Typed`].
struct Erase;

impl ModelTask for Erase {
    type Output = Arc<dyn Dyn>;

    fn run<M: Manipulator<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
        self,
        models: Models<M, NQ>,
    ) -> qilc::Result<Arc<dyn Dyn>> {
        let about = About::of(&models);
        Ok(Arc::new(Typed::<M, NQ, NX> {
            model: models.nominal,
            about,
        }))
    }
}

/// A concrete model with its sizes.
struct Typed<M, const NQ: usize, const NX: usize> {
    model: M,
    about: About,
}

impl<M: 'static, const NQ: usize, const NX: usize> Typed<M, NQ, NX> {
    /// The model as a serial chain, for its kinematics (the paper arm has no URDF frames).
    fn chain(&self) -> qilc::Result<&SerialChain<NQ>> {
        let model: &dyn Any = &self.model;
        model
            .downcast_ref::<SerialChain<NQ>>()
            .ok_or(qilc::Error::InvalidParameter {
                name: "robot family",
                value: 0.0,
                reason: "the paper's 2-link arm has no URDF frames: use Robot.builtin(\"two_link\") for the same arm with its kinematics",
            })
    }
}

impl<M, const NQ: usize, const NX: usize> Dyn for Typed<M, NQ, NX>
where
    M: Manipulator<NQ, NX> + 'static,
{
    fn nq(&self) -> usize {
        NQ
    }

    fn theta(&self) -> Vec<f64> {
        self.model.parameters().to_vec()
    }

    fn parameter_names(&self) -> Vec<String> {
        self.model.parameter_names()
    }

    fn positive(&self) -> Vec<bool> {
        self.model.positive_parameters()
    }

    fn about(&self) -> &About {
        &self.about
    }

    fn mass_matrix(&self, q: &[f64], theta: &[f64]) -> Vec<f64> {
        let m = self.model.mass_matrix(&sv::<NQ>(q), theta);
        // Row-major.
        m.transpose().iter().copied().collect()
    }

    fn bias(&self, q: &[f64], qd: &[f64], theta: &[f64]) -> Vec<f64> {
        let b = self.model.bias(&sv::<NQ>(q), &sv::<NQ>(qd), theta);
        b.iter().copied().collect()
    }

    fn gravity(&self, q: &[f64], theta: &[f64]) -> Vec<f64> {
        let g = self.model.gravity(&sv::<NQ>(q), theta);
        g.iter().copied().collect()
    }

    fn forward_dynamics(&self, q: &[f64], qd: &[f64], tau: &[f64], theta: &[f64]) -> Vec<f64> {
        let a = self
            .model
            .forward_dynamics(&sv::<NQ>(q), &sv::<NQ>(qd), &sv::<NQ>(tau), theta);
        a.iter().copied().collect()
    }

    fn inverse_dynamics(&self, q: &[f64], qd: &[f64], qdd: &[f64], theta: &[f64]) -> Vec<f64> {
        let t = self
            .model
            .inverse_dynamics(&sv::<NQ>(q), &sv::<NQ>(qd), &sv::<NQ>(qdd), theta);
        t.iter().copied().collect()
    }

    fn linearize(
        &self,
        servo: &ServoData,
        reference: &RefData,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)> {
        let servo = servo.typed::<NQ>()?;
        let reference = reference.typed::<NQ>()?;
        let map = StepMap::<M, NQ, NX>::new(&self.model, &servo, reference.grid().dt());
        let lin = map.linearize(&reference, &samples::<NX>(x), &samples::<NQ>(u), theta)?;
        Ok((flat_rows(&lin.a), flat_rows(&lin.b)))
    }

    fn simulate(
        &self,
        servo: &ServoData,
        reference: &RefData,
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)> {
        let servo = servo.typed::<NQ>()?;
        let reference = reference.typed::<NQ>()?;
        let map = StepMap::<M, NQ, NX>::new(&self.model, &servo, reference.grid().dt());
        let traj = map.simulate(&reference, &samples::<NQ>(u), theta)?;
        Ok((flat(&traj.states), flat(&traj.torques)))
    }

    fn frame(&self, name: &str) -> qilc::Result<Frame> {
        self.chain()?.frame(name)
    }

    fn frame_pose(&self, frame: &Frame, q: &[f64]) -> Vec<f64> {
        match self.chain() {
            Ok(c) => {
                let t = c.forward_kinematics(frame, &sv::<NQ>(q)).homogeneous();
                t.transpose().iter().copied().collect()
            }
            Err(_) => vec![f64::NAN; 16],
        }
    }

    fn frame_jacobian(&self, frame: &Frame, q: &[f64]) -> Vec<f64> {
        match self.chain() {
            Ok(c) => {
                let (_, j) = c.frame_jacobian(frame, &sv::<NQ>(q));
                j.transpose().iter().copied().collect()
            }
            Err(_) => vec![f64::NAN; 6 * NQ],
        }
    }

    fn inverse_kinematics(
        &self,
        frame: &Frame,
        target: &[f64],
        q0: &[f64],
        mask: Option<TaskMask>,
    ) -> qilc::Result<Vec<f64>> {
        let chain = self.chain()?;
        let t = nalgebra::Matrix4::from_row_slice(target);
        let bottom = [t[(3, 0)], t[(3, 1)], t[(3, 2)], t[(3, 3)]];
        if bottom != [0.0, 0.0, 0.0, 1.0] {
            return Err(qilc::Error::InvalidPose {
                sample: None,
                reason: format!(
                    "the last row of a homogeneous pose must be [0, 0, 0, 1], not {bottom:?}"
                ),
            });
        }
        let pose = Pose::new(
            t.fixed_view::<3, 3>(0, 0).into_owned(),
            t.fixed_view::<3, 1>(0, 3).into_owned(),
        )?;
        let mut settings = IkSettings::<NQ>::default();
        if let Some(m) = mask {
            settings = settings.with_mask(m);
        }
        let sol = chain.inverse_kinematics(frame, &pose, &sv::<NQ>(q0), &settings)?;
        Ok(sol.q.iter().copied().collect())
    }

    fn step_map(
        &self,
        servo: &ServoData,
        reference: &RefData,
        t: usize,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<Vec<f64>> {
        let servo = servo.typed::<NQ>()?;
        let reference = reference.typed::<NQ>()?;
        let map = StepMap::<M, NQ, NX>::new(&self.model, &servo, reference.grid().dt());
        let next = map.step(&sv::<NX>(x), &sv::<NQ>(u), &reference.state::<NX>(t), theta);
        Ok(next.iter().copied().collect())
    }
}
