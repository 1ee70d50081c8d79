//! The URDF loader on mutated shipped robots: a typed URDF error naming the file, or a chain
//! whose limits, mass matrix and bias are finite.

use std::fmt::Debug;

use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::TestCaseError;
use qilc::model::SerialChain;
use qilc::prelude::*;
use qilc::scenario::BUILTIN_ROBOTS;
use std::result::Result;

use crate::harness::{config, finite, no_panic, tmp_dir};

#[derive(Debug, Clone)]
enum UrdfMutation {
    /// Delete the k-th `name="value"` attribute.
    DeleteAttribute(Index),
    /// Delete the k-th element (to its `/>` or its closing tag).
    DeleteElement(Index),
    /// Replace the k-th number in an attribute value.
    Number(Index, &'static str),
    Truncate(Index),
}

fn urdf_mutation() -> impl Strategy<Value = UrdfMutation> {
    prop_oneof![
        any::<Index>().prop_map(UrdfMutation::DeleteAttribute),
        any::<Index>().prop_map(UrdfMutation::DeleteElement),
        (
            any::<Index>(),
            prop::sample::select(vec![
                "nan", "NaN", "-1", "-0", "0", "1e300", "-1e300", "1e-300", "inf", "-inf", "abc",
                "", "1e12", "-1e12", "1.5.2", "0x10", "1e6", "5e-324",
            ])
        )
            .prop_map(|(i, s)| UrdfMutation::Number(i, s)),
        any::<Index>().prop_map(UrdfMutation::Truncate),
    ]
}

fn mutate_urdf(text: &str, m: &UrdfMutation) -> String {
    match m {
        UrdfMutation::DeleteAttribute(i) => {
            let at: Vec<usize> = text.match_indices("=\"").map(|(k, _)| k).collect();
            if at.is_empty() {
                return text.to_string();
            }
            let eq = at[i.index(at.len())];
            let start = text[..eq].rfind(char::is_whitespace).unwrap_or(eq);
            // To the closing quote, or to the end of a truncated text that has none.
            let end = text[eq + 2..]
                .find('"')
                .map_or(text.len(), |k| eq + 2 + k + 1);
            format!("{}{}", &text[..start], &text[end..])
        }
        UrdfMutation::DeleteElement(i) => {
            let at: Vec<usize> = text
                .match_indices('<')
                .map(|(k, _)| k)
                .filter(|&k| text[k + 1..].starts_with(|c: char| c.is_ascii_alphabetic()))
                .collect();
            if at.is_empty() {
                return text.to_string();
            }
            let start = at[i.index(at.len())];
            let tag: String = text[start + 1..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            let open_end = start + text[start..].find('>').unwrap_or(0);
            let end = if text[..=open_end].ends_with("/>") {
                open_end + 1
            } else {
                let close = format!("</{tag}>");
                text[start..]
                    .find(&close)
                    .map_or(open_end + 1, |k| start + k + close.len())
            };
            format!("{}{}", &text[..start], &text[end..])
        }
        UrdfMutation::Number(i, s) => {
            // Numbers inside attribute values.
            let mut spans = Vec::new();
            let mut inside = false;
            let b = text.as_bytes();
            let mut k = 0;
            while k < b.len() {
                if b[k] == b'"' {
                    inside = !inside;
                    k += 1;
                    continue;
                }
                if inside && (b[k].is_ascii_digit() || b[k] == b'-' || b[k] == b'.') {
                    let start = k;
                    while k < b.len() && (b[k].is_ascii_digit() || b"-.eE+".contains(&b[k])) {
                        k += 1;
                    }
                    spans.push((start, k));
                    continue;
                }
                k += 1;
            }
            if spans.is_empty() {
                return text.to_string();
            }
            let (a, z) = spans[i.index(spans.len())];
            format!("{}{}{}", &text[..a], s, &text[z..])
        }
        UrdfMutation::Truncate(i) => {
            let mut k = i.index(text.len() + 1);
            while !text.is_char_boundary(k) {
                k -= 1;
            }
            text[..k].to_string()
        }
    }
}

/// Load a chain of `NQ` joints and evaluate its dynamics at rest and at a random pose: a
/// typed error or finite numbers.
fn load_chain<const NQ: usize, const NX: usize>(
    text: &str,
    root: &str,
    tip: &str,
    q: &[f64],
    input: &dyn Debug,
) -> Result<(), TestCaseError>
where
    SerialChain<NQ>: Manipulator<NQ, NX>,
{
    let chain = no_panic("SerialChain::from_urdf_named", input, || {
        SerialChain::<NQ>::from_urdf_named(text, "mutated.urdf", root, tip)
    })?;
    let chain = match chain {
        Ok(c) => c,
        Err(e) => {
            prop_assert!(
                matches!(e, qilc::Error::Urdf { .. }),
                "not a URDF error: {e:?}\ninput: {input:#?}"
            );
            prop_assert!(
                e.to_string().contains("mutated.urdf"),
                "the error does not name the file: {e}"
            );
            return Ok(());
        }
    };
    finite("moving mass", &[chain.moving_mass()], input)?;
    let l = *chain.limits();
    for j in 0..NQ {
        prop_assert!(
            !(l.lower[j].is_nan() || l.upper[j].is_nan() || l.lower[j] > l.upper[j]),
            "limits {l:?}\ninput: {input:#?}"
        );
        prop_assert!(
            !(l.effort[j].is_nan() || l.velocity[j].is_nan()),
            "limits {l:?}\ninput: {input:#?}"
        );
    }
    let chain = no_panic("with_parameters", input, || {
        chain.with_parameters(qilc::model::serial::Parameters::payload(
            qilc::model::serial::Payload::point(1.0, [0.0, 0.0, 0.05]),
        ))
    })?;
    let Ok(chain) = chain else { return Ok(()) };
    let th = chain.parameters();
    for pose in [
        SVector::<f64, NQ>::zeros(),
        SVector::from_fn(|j, _| {
            let (lo, hi) = (l.lower[j].max(-3.0), l.upper[j].min(3.0));
            if lo <= hi {
                lo + (hi - lo) * q[j % q.len()]
            } else {
                0.0
            }
        }),
    ] {
        let m: SMatrix<f64, NQ, NQ> =
            no_panic("mass_matrix", input, || chain.mass_matrix(&pose, th))?;
        finite("M(q)", m.iter(), input)?;
        let b = no_panic("bias", input, || {
            chain.bias(&pose, &SVector::from_element(0.5), th)
        })?;
        finite("bias(q, q̇)", b.iter(), input)?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(1500))]

    /// Mutated shipped robots: `actuated_joint_count` and `from_urdf_named` give a typed URDF
    /// error naming the file, or a chain whose limits, mass matrix and bias are finite.
    #[test]
    fn mutated_urdf_robots(
        robot in any::<Index>(),
        mutations in prop::collection::vec(urdf_mutation(), 1..=2),
        q in prop::collection::vec(0.0..1.0f64, 7),
    ) {
        let b = &BUILTIN_ROBOTS[robot.index(BUILTIN_ROBOTS.len())];
        let mut text = b.urdf.to_string();
        for m in &mutations {
            text = mutate_urdf(&text, m);
        }
        let input = (b.name, &mutations, &text);
        let count = no_panic("actuated_joint_count", &input, || {
            qilc::model::serial::actuated_joint_count(&text, "mutated.urdf", b.root, b.tip)
        })?;
        if let Err(e) = &count {
            prop_assert!(matches!(e, qilc::Error::Urdf { .. }), "not a URDF error: {e:?}\ninput: {input:#?}");
        }
        // Load with the robot's own joint count (a wrong count must be a typed error too).
        match b.name {
            "two_link" => load_chain::<2, 4>(&text, b.root, b.tip, &q, &input)?,
            "so101" => load_chain::<5, 10>(&text, b.root, b.tip, &q, &input)?,
            "ur5" => load_chain::<6, 12>(&text, b.root, b.tip, &q, &input)?,
            _ => load_chain::<7, 14>(&text, b.root, b.tip, &q, &input)?,
        }
    }
}

#[test]
fn urdf_files_that_are_not_utf8_are_io_errors() {
    let dir = tmp_dir("urdf-bytes");
    let file = dir.join("bad.urdf");
    let mut bytes = BUILTIN_ROBOTS[0].urdf.as_bytes().to_vec();
    bytes.insert(40, 0xff);
    std::fs::write(&file, bytes).unwrap();
    let e = SerialChain::<2>::from_urdf(&file, "world", "link2").unwrap_err();
    assert!(e.to_string().contains("bad.urdf"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
