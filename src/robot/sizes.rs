//! The one table of supported sizes: the run-time joint count of a robot mapped to the
//! library's static sizes `NQ` (joints) and `NX = 2·NQ` (states). Supporting another size is
//! one line here (and a longer release build: each size instantiates the trial loop, the
//! solvers and the estimators once).

use super::{Family, ModelSource, ModelTask, SizeTask};
use crate::error::{Error, Result};
use crate::model::{SerialChain, TwoLinkArm};

/// The largest joint count the run-time dispatch supports (the library's generic code takes
/// any `NQ`).
pub const MAX_JOINTS: usize = 7;

/// Run `task` at `joints` joints (`1..=MAX_JOINTS`), or [`Error::UnsupportedJointCount`].
pub fn at_size<T: SizeTask>(joints: usize, task: T) -> Result<T::Output> {
    match joints {
        1 => task.run::<1, 2>(),
        2 => task.run::<2, 4>(),
        3 => task.run::<3, 6>(),
        4 => task.run::<4, 8>(),
        5 => task.run::<5, 10>(),
        6 => task.run::<6, 12>(),
        7 => task.run::<7, 14>(),
        joints => Err(Error::UnsupportedJointCount {
            joints,
            max: MAX_JOINTS,
        }),
    }
}

/// Run `task` on the models `source` builds, at the source's family and joint count. The
/// errors the task returns name joints with the robot's joint names
/// ([`Error::with_joint_names`]).
pub fn dispatch<S: ModelSource + ?Sized, T: ModelTask>(source: &S, task: T) -> Result<T::Output> {
    macro_rules! run {
        ($m:ty, $nq:literal, $nx:literal, $models:expr) => {{
            let models = $models;
            let names = models.joint_names.clone();
            task.run::<$m, $nq, $nx>(models)
                .map_err(|e| e.with_joint_names(&names))
        }};
    }
    macro_rules! chain {
        ($nq:literal, $nx:literal) => {
            run!(SerialChain<$nq>, $nq, $nx, source.chain_models::<$nq>()?)
        };
    }
    match source.family()? {
        Family::PaperArm => run!(TwoLinkArm, 2, 4, source.paper_models()?),
        Family::Chain { joints } => match joints {
            1 => chain!(1, 2),
            2 => chain!(2, 4),
            3 => chain!(3, 6),
            4 => chain!(4, 8),
            5 => chain!(5, 10),
            6 => chain!(6, 12),
            7 => chain!(7, 14),
            joints => Err(Error::UnsupportedJointCount {
                joints,
                max: MAX_JOINTS,
            }),
        },
    }
}
