//! What a trial runs on. [`Plant`] is the seam a hardware driver implements; [`SimulatedPlant`]
//! is the model with the true parameters, optional Gaussian measurement noise from a seeded RNG,
//! and the actuator saturation of its servo loop.

use nalgebra::SVector;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use crate::discrete::{Pd, StepMap};
use crate::error::{Error, Result, non_negative};
use crate::model::Manipulator;
use crate::reference::Reference;

/// The data one trial returns.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialData<const NQ: usize, const NX: usize> {
    /// Measured states `y(t) = x(t) + v(t)`, `t = 1..N`.
    pub measured: Vec<SVector<f64, NX>>,
    /// Applied torques `τ(t)`, `t = 0..N−1` (feed-forward + servo, after saturation).
    pub torques: Vec<SVector<f64, NQ>>,
    /// The true states `x(1..N)` where known (simulation); used only to score the trial.
    pub truth: Option<Vec<SVector<f64, NX>>>,
}

/// Something that runs one trial of the repeated motion under a feed-forward input.
pub trait Plant<const NQ: usize, const NX: usize> {
    /// Run the trial from `x0 = r(0)` under `u(0..N−1)` and return what was measured.
    fn run_trial(
        &mut self,
        reference: &Reference<NQ>,
        u: &[nalgebra::SVector<f64, NQ>],
    ) -> Result<TrialData<NQ, NX>>;
}

/// A simulated robot: the model with its true parameters under a servo loop, plus optional
/// zero-mean Gaussian measurement noise with per-state standard deviation `σ`.
///
/// As on a real robot, the servo loop acts on the *measured* state: at sample `t ≥ 1` the
/// applied torque is `τ(t) = sat(u(t) + Kp(q_d − y_q(t)) + Kd(q̇_d − y_q̇(t)))`, so sensor noise
/// enters the loop (at `t = 0` it sees the exact `x0`); a servo with a delay
/// ([`Pd::with_delay`]) uses `y(t − d)` instead, `x0` while `t ≤ d`. The reported torques are therefore a
/// function of `u` and the measurements alone ([`Pd::torques_from_measurements`]), which is what
/// a learner on hardware can reconstruct.
///
/// ```
/// use qilc::prelude::*;
/// let grid = Grid::new(0.01, 50)?;
/// let reference = Reference::cosine_swing(&grid, [0.5, 0.5]);
/// let mut plant = SimulatedPlant::new(TwoLinkArm::paper(), Pd::diagonal([50.0; 2], [10.0; 2]))
///     .measurement_noise([0.01; 4])?
///     .seed(7);
/// let u = vec![nalgebra::SVector::<f64, 2>::zeros(); 50];
/// let data = plant.run_trial(&reference, &u)?;
/// assert_eq!(data.measured.len(), 50);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug)]
pub struct SimulatedPlant<M, const NQ: usize, const NX: usize> {
    model: M,
    servo: Pd<NQ>,
    noise: Option<SVector<f64, NX>>,
    rng: StdRng,
}

impl<M, const NQ: usize, const NX: usize> SimulatedPlant<M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// A noise-free plant (seed 0).
    pub fn new(model: M, servo: Pd<NQ>) -> Self {
        Self {
            model,
            servo,
            noise: None,
            rng: StdRng::seed_from_u64(0),
        }
    }

    /// Gaussian measurement noise with standard deviation `sigma[i]` on state `i`.
    pub fn measurement_noise(mut self, sigma: [f64; NX]) -> Result<Self> {
        crate::error::per_component("measurement noise σ", true, sigma.iter(), non_negative)?;
        self.noise = Some(SVector::from(sigma));
        Ok(self)
    }

    /// Seed the noise generator (ChaCha12, reproducible across platforms).
    pub fn seed(mut self, seed: u64) -> Self {
        self.rng = StdRng::seed_from_u64(seed);
        self
    }

    /// The true model.
    pub fn model(&self) -> &M {
        &self.model
    }
}

impl<M, const NQ: usize, const NX: usize> Plant<NQ, NX> for SimulatedPlant<M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    fn run_trial(
        &mut self,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
    ) -> Result<TrialData<NQ, NX>> {
        self.servo.validate()?;
        let n = reference.grid().len();
        crate::discrete::check_input(u, n)?;
        let map = StepMap::new(&self.model, &self.servo, reference.grid().dt());
        let theta = self.model.parameters();
        let mut x = reference.state::<NX>(0);
        // The servo sees the exact x0 at t = 0 (identical initial condition), then the sensor:
        // seen[s] = y(s), seen[0] = x0; with a delay it acts on y(t − d).
        let mut seen = Vec::with_capacity(n + 1);
        seen.push(x);
        let mut truth = Vec::with_capacity(n);
        let mut measured = Vec::with_capacity(n);
        let mut torques = Vec::with_capacity(n);
        for (t, ut) in u.iter().enumerate() {
            let tau = self
                .servo
                .applied(ut, self.servo.seen(&seen, t), &reference.state::<NX>(t));
            x = map.rk4(&x, &tau, theta);
            if x.iter().any(|v| !v.is_finite()) {
                return Err(Error::SimulationDiverged {
                    trial: usize::MAX,
                    sample: t + 1,
                });
            }
            let y = match &self.noise {
                None => x,
                Some(sigma) => {
                    x + SVector::<f64, NX>::from_fn(|i, _| {
                        let z: f64 = StandardNormal.sample(&mut self.rng);
                        sigma[i] * z
                    })
                }
            };
            torques.push(tau);
            truth.push(x);
            measured.push(y);
            seen.push(y);
        }
        Ok(TrialData {
            measured,
            torques,
            truth: Some(truth),
        })
    }
}
