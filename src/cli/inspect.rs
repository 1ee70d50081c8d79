//! `qilc inspect`: the chain a URDF gives (joints, axes, limits, link masses, gravity torques
//! at q = 0), or its dynamics at given states as one JSON object per row.

use std::path::Path;

use super::{Res, read};

/// `qilc inspect`: dispatch on the chain's joint count.
pub(super) fn inspect(
    urdf: &Path,
    root: &str,
    tip: &str,
    states: Option<&Path>,
    gravity: &str,
) -> Res<()> {
    use qilc::model::serial::actuated_joint_count;
    let text = read(urdf)?;
    let file = urdf.display().to_string();
    let g: Vec<f64> = gravity
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--gravity `{gravity}`: expected three numbers x,y,z"))?;
    let g: [f64; 3] = g
        .try_into()
        .map_err(|_| format!("--gravity `{gravity}`: expected three numbers x,y,z"))?;
    let states = match states {
        Some(p) => Some((p.display().to_string(), read(p)?)),
        None => None,
    };
    let n = actuated_joint_count(&text, &file, root, tip)?;
    macro_rules! dispatch {
        ($($nq:literal => $nx:literal),*) => {
            match n {
                $($nq => inspect_chain::<$nq, $nx>(&text, &file, root, tip, g, states.as_ref()),)*
                n => Err(format!("{file}: the chain has {n} actuated joints; qilc's command line handles 1 to 7").into()),
            }
        };
    }
    dispatch!(1 => 2, 2 => 4, 3 => 6, 4 => 8, 5 => 10, 6 => 12, 7 => 14)
}

/// Load the chain of `NQ` joints and print its description, or (with `states`) M(q), the bias
/// C q̇ + g + friction, g(q) and q̈ at every row of the states file as JSON.
fn inspect_chain<const NQ: usize, const NX: usize>(
    text: &str,
    file: &str,
    root: &str,
    tip: &str,
    gravity: [f64; 3],
    states: Option<&(String, String)>,
) -> Res<()>
where
    qilc::model::SerialChain<NQ>: qilc::model::Manipulator<NQ, NX>,
{
    use nalgebra::SVector;
    use qilc::model::Manipulator;
    use qilc::model::serial::{LinkRole, SerialChain};
    let chain = SerialChain::<NQ>::from_urdf_named(text, file, root, tip)?.with_gravity(gravity)?;
    let th: [f64; 0] = [];
    let Some((states_file, states_text)) = states else {
        let info = chain.info();
        let l = chain.limits();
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
        let g0 = chain.gravity(&SVector::<f64, NQ>::zeros(), &th);
        println!(
            "gravity torques at q = 0 (N·m): [{}]",
            g0.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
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
    for row in rows {
        let q = SVector::<f64, NQ>::from_fn(|j, _| row[j]);
        let qd = SVector::<f64, NQ>::from_fn(|j, _| row[NQ + j]);
        let tau = SVector::<f64, NQ>::from_fn(|j, _| row[2 * NQ + j]);
        let m = chain.mass_matrix(&q, &th);
        let rows_m: Vec<String> = (0..NQ)
            .map(|i| json(&(0..NQ).map(|j| m[(i, j)]).collect::<Vec<_>>()))
            .collect();
        let bias = chain.bias(&q, &qd, &th);
        let grav = chain.gravity(&q, &th);
        let qdd = chain.forward_dynamics(&q, &qd, &tau, &th);
        println!(
            "{{\"m\": [{}], \"bias\": {}, \"gravity\": {}, \"qdd\": {}}}",
            rows_m.join(","),
            json(bias.as_slice()),
            json(grav.as_slice()),
            json(qdd.as_slice())
        );
    }
    Ok(())
}
