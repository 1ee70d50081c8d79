//! `qilc inspect`: the chain a URDF gives (joints, axes, limits, link masses, gravity torques
//! at q = 0), or its dynamics at given states as one JSON object per row.

use std::path::Path;

use nalgebra::SVector;
use qilc::model::serial::{ChainInfo, Frame, LinkRole, ParsedUrdf};
use qilc::model::{Manipulator, SerialChain};
use qilc::robot::{Family, ModelSource, ModelTask, Models, dispatch};

use super::{Res, read};

/// The URDF chain `qilc inspect` looks at, parsed once, as a source of typed models.
struct Inspected<'a> {
    urdf: ParsedUrdf,
    root: &'a str,
    tip: &'a str,
    gravity: [f64; 3],
}

impl ModelSource for Inspected<'_> {
    fn family(&self) -> qilc::Result<Family> {
        Ok(Family::Chain {
            joints: self.urdf.joint_count(self.root, self.tip)?,
        })
    }

    fn chain_models<const NQ: usize>(&self) -> qilc::Result<Models<SerialChain<NQ>, NQ>> {
        Models::single(
            SerialChain::<NQ>::from_parsed(&self.urdf, self.root, self.tip)?
                .with_gravity(self.gravity)?,
        )
    }
}

/// `qilc inspect`: the chain's description, or its dynamics at the rows of a states file, at
/// the chain's size (through the robot boundary).
pub(super) fn inspect(
    urdf: &Path,
    root: &str,
    tip: &str,
    states: Option<&Path>,
    gravity: &str,
    frame: Option<&str>,
) -> Res<()> {
    let text = read(urdf)?;
    let file = urdf.display().to_string();
    let g: Vec<f64> = gravity
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--gravity `{gravity}`: expected three numbers x,y,z"))?;
    let gravity: [f64; 3] = g
        .try_into()
        .map_err(|_| format!("--gravity `{gravity}`: expected three numbers x,y,z"))?;
    let states = match states {
        Some(p) => Some((p.display().to_string(), read(p)?)),
        None => None,
    };
    let source = Inspected {
        urdf: ParsedUrdf::parse(&text, &file)?,
        root,
        tip,
        gravity,
    };
    let task = Inspect {
        source: &source,
        states: states.as_ref(),
        frame,
    };
    dispatch(&source, task)?
}

/// The inspection at the chain's size.
struct Inspect<'a> {
    source: &'a Inspected<'a>,
    states: Option<&'a (String, String)>,
    frame: Option<&'a str>,
}

impl ModelTask for Inspect<'_> {
    type Output = Res<()>;

    fn run<M: Manipulator<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
        self,
        models: Models<M, NQ>,
    ) -> qilc::Result<Res<()>> {
        let chain =
            SerialChain::<NQ>::from_parsed(&self.source.urdf, self.source.root, self.source.tip)?;
        let frame = match self.frame {
            Some(name) => Some(chain.frame(name)?),
            None => None,
        };
        let kinematics = frame.as_ref().map(|f| (&chain, f));
        Ok(inspect_chain::<M, NQ, NX>(
            self.source,
            chain.info(),
            &models,
            self.states,
            kinematics,
        ))
    }
}

/// Print the chain's description, or (with `states`) M(q), the bias C q̇ + g + friction, g(q)
/// and q̈ at every row of the states file as JSON, and with a frame its pose and Jacobian.
fn inspect_chain<M: Manipulator<NQ, NX>, const NQ: usize, const NX: usize>(
    source: &Inspected<'_>,
    info: &ChainInfo,
    models: &Models<M, NQ>,
    states: Option<&(String, String)>,
    kinematics: Option<(&SerialChain<NQ>, &Frame)>,
) -> Res<()> {
    let (file, root, tip, gravity) = (source.urdf.file(), source.root, source.tip, source.gravity);
    let chain = &models.nominal;
    let th = chain.parameters();
    let Some((states_file, states_text)) = states else {
        let l = models.limits.as_ref().ok_or("a URDF chain has limits")?;
        println!(
            "robot `{}` ({file}), chain {root} → {tip}: {NQ} actuated joints, gravity {:?} m/s²",
            info.robot, gravity
        );
        println!(
            "{:>2}  {:<24} {:<10} {:<22} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
            "#",
            "joint",
            "type",
            "axis",
            "lower",
            "upper",
            "velocity",
            "effort",
            "damping",
            "friction"
        );
        for (j, ji) in info.joints.iter().enumerate() {
            let [ax, ay, az] = ji.axis;
            println!(
                "{:>2}  {:<24} {:<10} {:<22} {:>9.4} {:>9.4} {:>9.4} {:>9.3} {:>8.4} {:>8.4}",
                j + 1,
                ji.name,
                ji.kind.as_str(),
                format!("[{ax:.3}, {ay:.3}, {az:.3}]"),
                l.lower[j],
                l.upper[j],
                l.velocity[j],
                l.effort[j],
                ji.damping,
                ji.friction
            );
        }
        println!("links (kg):");
        for link in &info.links {
            let role = match link.role {
                LinkRole::Moving { body } => format!("moved by joint {}", body + 1),
                LinkRole::Lumped { body } => format!("held, lumped into joint {}'s body", body + 1),
                LinkRole::Static => "fixed to the root".into(),
                LinkRole::Outside => "not below the root".into(),
            };
            println!("  {:<28} {:>10.6}  {role}", link.name, link.mass);
        }
        println!(
            "mass moved by the joints {:.6} kg, fixed to the root {:.6} kg",
            info.moving_mass(),
            info.static_mass()
        );
        let g0 = chain.gravity(&SVector::<f64, NQ>::zeros(), th);
        println!(
            "gravity torques at q = 0 (N·m): [{}]",
            g0.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if let Some((chain, frame)) = kinematics {
            let p = chain.forward_kinematics(frame, &SVector::zeros()).position;
            let body = match frame.body() {
                Some(b) => format!("moves with joint {}", b + 1),
                None => "fixed to the root".into(),
            };
            println!(
                "frame `{}` ({body}) at q = 0: origin [{:.6}, {:.6}, {:.6}] m",
                frame.name(),
                p[0],
                p[1],
                p[2]
            );
        }
        return Ok(());
    };
    let names: Vec<String> = ["q", "qd", "tau"]
        .iter()
        .flat_map(|p| (1..=NQ).map(move |j| format!("{p}{j}")))
        .collect();
    let cols: Vec<&str> = names.iter().map(String::as_str).collect();
    let rows = qilc::table::read_columns(states_file, states_text, &cols, false)?;
    let json = |v: &[f64]| -> String {
        let parts: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
        format!("[{}]", parts.join(","))
    };
    for (k, row) in rows.iter().enumerate() {
        let q = SVector::<f64, NQ>::from_fn(|j, _| row[j]);
        let qd = SVector::<f64, NQ>::from_fn(|j, _| row[NQ + j]);
        let tau = SVector::<f64, NQ>::from_fn(|j, _| row[2 * NQ + j]);
        let m = chain.mass_matrix(&q, th);
        let rows_m: Vec<String> = (0..NQ)
            .map(|i| json(&(0..NQ).map(|j| m[(i, j)]).collect::<Vec<_>>()))
            .collect();
        let bias = chain.bias(&q, &qd, th);
        let grav = chain.gravity(&q, th);
        let qdd = chain.forward_dynamics(&q, &qd, &tau, th);
        // JSON has no NaN or ∞: a state whose dynamics overflow is refused, naming its line.
        let quantities = [
            ("m", m.as_slice()),
            ("bias", bias.as_slice()),
            ("gravity", grav.as_slice()),
            ("qdd", qdd.as_slice()),
        ];
        if let Some((what, _)) = quantities
            .iter()
            .find(|(_, v)| v.iter().any(|x| !x.is_finite()))
        {
            return Err(qilc::Error::DataFile {
                file: states_file.to_string(),
                line: k + 2,
                reason: format!(
                    "the dynamics at this state overflow (`{what}` is not finite): the \
                     velocities or torques are too large for f64"
                ),
            }
            .into());
        }
        let frame = match kinematics {
            Some((kin, frame)) => {
                let (pose, jac) = kin.frame_jacobian(frame, &q);
                let t = pose.homogeneous();
                let t_rows: Vec<String> = (0..4)
                    .map(|i| json(&(0..4).map(|j| t[(i, j)]).collect::<Vec<_>>()))
                    .collect();
                let j_rows: Vec<String> = (0..6)
                    .map(|i| json(&(0..NQ).map(|j| jac[(i, j)]).collect::<Vec<_>>()))
                    .collect();
                format!(
                    ", \"frame_pose\": [{}], \"frame_jacobian\": [{}]",
                    t_rows.join(","),
                    j_rows.join(",")
                )
            }
            None => String::new(),
        };
        println!(
            "{{\"m\": [{}], \"bias\": {}, \"gravity\": {}, \"qdd\": {}{frame}}}",
            rows_m.join(","),
            json(bias.as_slice()),
            json(grav.as_slice()),
            json(qdd.as_slice())
        );
    }
    Ok(())
}
