//! Running a scenario: the dispatch from the file's robot to the library's generic code
//! (through the robot boundary, [`crate::robot`]), the typed setting and experiments built from
//! the spec ([`build`]), the runs and their results in a form that does not depend on the
//! robot's size ([`results`]), Monte-Carlo sweeps over noise seeds ([`monte_carlo`]), and the
//! simulated plant behind a size-independent interface ([`plant`]).

mod build;
mod monte_carlo;
mod plant;
mod results;

pub(crate) use build::Env;
pub use build::MODEL_ALLOWANCE;
pub use monte_carlo::{Band, SeedValues, quantile};
pub use plant::{ScenarioPlant, TrialRows};
pub use results::{RunResult, ScenarioResult, TrialRow};

/// Run the generic function `$f::<M, NQ, NX>(scenario, models, args…)` on the scenario's
/// robot at its size, through the robot boundary ([`crate::robot::dispatch`]): the paper arm or
/// a URDF chain, whatever θ it holds. Arguments are `name: Type = value` (types may borrow for
/// `'t`).
macro_rules! on_robot {
    ($scenario:expr, $f:ident -> $out:ty $(, $name:ident : $ty:ty = $val:expr)*) => {{
        struct Task<'t> {
            scenario: &'t Scenario,
            $($name: $ty,)*
        }
        impl crate::robot::ModelTask for Task<'_> {
            type Output = $out;
            fn run<M: crate::model::Manipulator<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
                self,
                models: crate::robot::Models<M, NQ>,
            ) -> Result<$out> {
                $f::<M, NQ, NX>(self.scenario, models $(, self.$name)*)
            }
        }
        let scenario: &Scenario = $scenario;
        crate::robot::dispatch(scenario, Task { scenario, $($name: $val,)* })
    }};
}
pub(crate) use on_robot;
