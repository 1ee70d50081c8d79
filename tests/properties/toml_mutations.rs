//! Mutations of TOML documents (scenarios and learning states) and of a file's bytes: deleted
//! and replaced values, resized arrays, unknown keys, truncation, bytes that are not UTF-8.

use std::fmt::Debug;

use proptest::prelude::*;
use proptest::sample::Index;

/// Numbers that break things: non-finite, signed zeros, the ends of the range, subnormals.
pub(crate) const FLOATS: &[f64] = &[
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    -1.0,
    0.5,
    1e308,
    -1e308,
    5e-324,
    1e-300,
    1e11,
    1e20,
];

/// Integers that break things (huge sample, trial and seed counts among them).
const INTS: &[i64] = &[
    0,
    -1,
    1,
    2,
    3,
    i64::MAX,
    i64::MIN,
    100_000_000_000,
    100_000_000,
];

/// What replaces a value.
#[derive(Debug, Clone)]
pub(crate) enum Replacement {
    Str(String),
    Bool(bool),
    Int(i64),
    Float(f64),
    /// Multiply a number by this (integers saturate).
    Scale(f64),
    EmptyTable,
    EmptyArray,
    /// Wrap the value in a one-element array (a scalar where a list is wanted or vice versa).
    Wrap,
}

/// Any [`Replacement`].
fn replacement() -> impl Strategy<Value = Replacement> {
    prop_oneof![
        prop_oneof![
            Just("".to_string()),
            Just("garbage".to_string()),
            Just("nan".to_string()),
            Just("panda".to_string()),
            Just("ukf".to_string()),
            Just("qp".to_string()),
            Just("dense".to_string()),
            Just("link_masses".to_string()),
            Just("../../etc/passwd".to_string()),
            Just("waypoints".to_string()),
            Just("csv".to_string()),
        ]
        .prop_map(Replacement::Str),
        any::<bool>().prop_map(Replacement::Bool),
        prop::sample::select(INTS).prop_map(Replacement::Int),
        prop::sample::select(FLOATS).prop_map(Replacement::Float),
        prop::sample::select(&[-1.0, 0.0, 0.5, 2.0, 1e-3, 1e3, 1e100][..])
            .prop_map(Replacement::Scale),
        Just(Replacement::EmptyTable),
        Just(Replacement::EmptyArray),
        Just(Replacement::Wrap),
    ]
}

/// One change to a TOML tree (paths are picked among all nodes by the index).
#[derive(Debug, Clone)]
pub(crate) enum TreeMutation {
    Delete(Index),
    Replace(Index, Replacement),
    /// Arrays: drop the last element (−1), repeat it (+1), or empty the array (0).
    Resize(Index, i8),
    UnknownKey(Index),
}

/// Any [`TreeMutation`].
pub(crate) fn tree_mutation() -> impl Strategy<Value = TreeMutation> {
    prop_oneof![
        any::<Index>().prop_map(TreeMutation::Delete),
        (any::<Index>(), replacement()).prop_map(|(i, r)| TreeMutation::Replace(i, r)),
        (any::<Index>(), -1i8..=1).prop_map(|(i, d)| TreeMutation::Resize(i, d)),
        any::<Index>().prop_map(TreeMutation::UnknownKey),
    ]
}

/// One change to the bytes of a file.
#[derive(Debug, Clone)]
pub(crate) enum ByteMutation {
    Truncate(Index),
    /// Insert bytes that are not UTF-8 (or a NUL).
    Insert(Index, Vec<u8>),
    Flip(Index, u8),
    Crlf,
}

/// Any [`ByteMutation`].
pub(crate) fn byte_mutation() -> impl Strategy<Value = ByteMutation> {
    prop_oneof![
        any::<Index>().prop_map(ByteMutation::Truncate),
        (
            any::<Index>(),
            prop::sample::select(vec![
                vec![0xff],
                vec![0xc3],
                vec![0xed, 0xa0, 0x80],
                vec![0],
                vec![0xfe, 0xff],
            ])
        )
            .prop_map(|(i, b)| ByteMutation::Insert(i, b)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| ByteMutation::Flip(i, b)),
        Just(ByteMutation::Crlf),
    ]
}

/// Apply a byte mutation in place (its index picks a position among the current bytes).
pub(crate) fn apply_bytes(bytes: &mut Vec<u8>, m: &ByteMutation) {
    match m {
        ByteMutation::Truncate(i) => {
            let k = i.index(bytes.len() + 1);
            bytes.truncate(k);
        }
        ByteMutation::Insert(i, b) => {
            let k = i.index(bytes.len() + 1);
            bytes.splice(k..k, b.iter().copied());
        }
        ByteMutation::Flip(i, b) => {
            if !bytes.is_empty() {
                let k = i.index(bytes.len());
                bytes[k] = *b;
            }
        }
        ByteMutation::Crlf => {
            let text = String::from_utf8_lossy(bytes).replace('\n', "\r\n");
            *bytes = text.into_bytes();
        }
    }
}

/// One step of a path into a TOML tree: a table key or an array index.
#[derive(Debug, Clone, PartialEq)]
enum Seg {
    Key(String),
    At(usize),
}

/// Every node's path under `v` (`here` is the path of `v`), `v` itself first.
fn paths(v: &toml::Value, here: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    out.push(here.clone());
    match v {
        toml::Value::Table(t) => {
            for (k, c) in t {
                here.push(Seg::Key(k.clone()));
                paths(c, here, out);
                here.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, c) in a.iter().enumerate() {
                here.push(Seg::At(i));
                paths(c, here, out);
                here.pop();
            }
        }
        _ => {}
    }
}

/// The node at `path`, if it is still there.
fn node_mut<'a>(v: &'a mut toml::Value, path: &[Seg]) -> Option<&'a mut toml::Value> {
    let mut v = v;
    for s in path {
        v = match (s, v) {
            (Seg::Key(k), toml::Value::Table(t)) => t.get_mut(k)?,
            (Seg::At(i), toml::Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

/// Apply a tree mutation in place (deleting or replacing the root does nothing).
fn apply_tree(doc: &mut toml::Value, m: &TreeMutation) {
    let mut all = Vec::new();
    paths(doc, &mut Vec::new(), &mut all);
    let pick = |i: &Index| all[i.index(all.len())].clone();
    match m {
        TreeMutation::Delete(i) => {
            let p = pick(i);
            if let Some((last, parent)) = p.split_last()
                && let Some(parent) = node_mut(doc, parent)
            {
                match (last, parent) {
                    (Seg::Key(k), toml::Value::Table(t)) => {
                        t.remove(k);
                    }
                    (Seg::At(k), toml::Value::Array(a)) => {
                        a.remove(*k);
                    }
                    _ => {}
                }
            }
        }
        TreeMutation::Replace(i, r) => {
            let p = pick(i);
            if p.is_empty() {
                return;
            }
            if let Some(v) = node_mut(doc, &p) {
                *v = match r {
                    Replacement::Str(s) => toml::Value::String(s.clone()),
                    Replacement::Bool(b) => toml::Value::Boolean(*b),
                    Replacement::Int(k) => toml::Value::Integer(*k),
                    Replacement::Float(x) => toml::Value::Float(*x),
                    Replacement::Scale(f) => match &*v {
                        toml::Value::Integer(k) => {
                            let x = *k as f64 * f;
                            toml::Value::Integer(if x >= i64::MAX as f64 {
                                i64::MAX
                            } else if x <= i64::MIN as f64 {
                                i64::MIN
                            } else {
                                x as i64
                            })
                        }
                        toml::Value::Float(x) => toml::Value::Float(*x * f),
                        other => other.clone(),
                    },
                    Replacement::EmptyTable => toml::Value::Table(toml::Table::new()),
                    Replacement::EmptyArray => toml::Value::Array(Vec::new()),
                    Replacement::Wrap => toml::Value::Array(vec![v.clone()]),
                };
            }
        }
        TreeMutation::Resize(i, d) => {
            // The array at or above the picked node.
            let mut p = pick(i);
            loop {
                if let Some(toml::Value::Array(a)) = node_mut(doc, &p) {
                    match d {
                        -1 => {
                            a.pop();
                        }
                        1 => {
                            if let Some(x) = a.last().cloned() {
                                a.push(x);
                            }
                        }
                        _ => a.clear(),
                    }
                    return;
                }
                if p.pop().is_none() {
                    return;
                }
            }
        }
        TreeMutation::UnknownKey(i) => {
            let mut p = pick(i);
            loop {
                if let Some(toml::Value::Table(t)) = node_mut(doc, &p) {
                    t.insert("unknown_key".into(), toml::Value::Integer(1));
                    return;
                }
                if p.pop().is_none() {
                    return;
                }
            }
        }
    }
}

/// A document after its tree and byte mutations.
pub(crate) fn mutate_toml(text: &str, tree: &[TreeMutation], bytes: &[ByteMutation]) -> Vec<u8> {
    let mut doc = toml::Value::Table(toml::from_str::<toml::Table>(text).unwrap());
    for m in tree {
        apply_tree(&mut doc, m);
    }
    let mut out = toml::to_string(&doc)
        .unwrap_or_else(|_| text.to_string())
        .into_bytes();
    for m in bytes {
        apply_bytes(&mut out, m);
    }
    out
}
