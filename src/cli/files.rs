//! The files a command writes, checked before anything runs: `qilc step`'s outputs against
//! every input (after resolving symbolic links and `..`), `--out` directories (creatable,
//! writable, named as the user gave them in every error), and the manifest of what `qilc run`
//! wrote into a scenario's directory, so that a later run removes the files it no longer
//! writes (and nothing else).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use qilc::hardware::{resolve, same_file};

use super::Res;

/// The manifest's file name in a scenario's output directory.
pub(super) const MANIFEST: &str = "manifest.txt";

/// Refuse outputs that are one of the inputs, or each other, under any name: each pair is
/// compared after [`resolve`] (and as files on disk, for hard links). `outputs` and `inputs`
/// are `(option, path)` as the user gave them. An output that is a directory is refused too.
pub(super) fn check_outputs(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Res<()> {
    let shown = |p: &Path| -> Res<String> {
        let r = resolve(p)?;
        Ok(if r == std::path::absolute(p).unwrap_or_default() {
            format!("`{}`", p.display())
        } else {
            format!("`{}` (resolves to {})", p.display(), r.display())
        })
    };
    for (k, (what, out)) in outputs.iter().enumerate() {
        if out.is_dir() {
            return Err(format!(
                "{what} `{}` is a directory; give the file to write",
                out.display()
            )
            .into());
        }
        let others = outputs[..k].iter().map(|(w, p)| (*w, *p, "also written"));
        let reads = inputs.iter().map(|(w, p)| (*w, *p, "read"));
        for (other, path, role) in others.chain(reads) {
            if same_file(out, path)? {
                return Err(format!(
                    "{what} {} is the {other} file {} ({role} by this command): refusing to \
                     overwrite it; choose another {what}",
                    shown(out)?,
                    shown(path)?
                )
                .into());
            }
        }
    }
    Ok(())
}

/// Make sure `out/<name>` is a directory this process can write in, before any work: every
/// error names `--out` as the user gave it. Returns the directory.
pub(super) fn prepare_out(out: &Path, name: &str) -> Res<PathBuf> {
    prepare_dir(out, &out.join(name))
}

/// [`prepare_out`] for the directory `dir` (errors name `--out` as `out`, the user's path).
pub(super) fn prepare_dir(out: &Path, dir: &Path) -> Res<PathBuf> {
    let dir = dir.to_path_buf();
    // The first ancestor that exists must be a directory.
    for a in dir.ancestors() {
        if a.as_os_str().is_empty() {
            break;
        }
        if a.exists() {
            if !a.is_dir() {
                return Err(format!(
                    "--out `{}`: `{}` is a file, not a directory",
                    out.display(),
                    a.display()
                )
                .into());
            }
            break;
        }
    }
    std::fs::create_dir_all(&dir).map_err(|e| {
        format!(
            "--out `{}`: cannot create the directory `{}`: {e}",
            out.display(),
            dir.display()
        )
    })?;
    tempfile::Builder::new()
        .prefix(".qilc-write-test.")
        .tempfile_in(&dir)
        .map_err(|e| {
            format!(
                "--out `{}`: cannot write in `{}`: {e}",
                out.display(),
                dir.display()
            )
        })?;
    Ok(dir)
}

/// Refuse up front if one of the files a run may write in `dir` exists as a directory (it
/// could not be replaced after the trials ran).
pub(super) fn check_writable_names(out: &Path, dir: &Path, names: &[String]) -> Res<()> {
    for n in names {
        let p = dir.join(n);
        if p.is_dir() {
            return Err(format!(
                "--out `{}`: `{}` is a directory, where the run writes a file",
                out.display(),
                p.display()
            )
            .into());
        }
    }
    Ok(())
}

/// Record the files just written into `dir` (paths under it) in its manifest, and remove the
/// files the previous manifest listed that this run did not write. Only plain files named in
/// the old manifest, directly in `dir`, are removed; returns their names.
pub(super) fn update_manifest(dir: &Path, written: &[PathBuf]) -> Res<Vec<String>> {
    let names: BTreeSet<String> = written
        .iter()
        .filter_map(|p| p.strip_prefix(dir).ok())
        .map(|p| p.display().to_string())
        .collect();
    let path = dir.join(MANIFEST);
    let old = std::fs::read_to_string(&path).unwrap_or_default();
    let mut removed = Vec::new();
    for name in old.lines().map(str::trim) {
        let plain = !name.is_empty()
            && !name.starts_with('#')
            && !name.contains(['/', '\\'])
            && name != ".."
            && name != MANIFEST;
        if plain && !names.contains(name) {
            let stale = dir.join(name);
            if stale.is_file() {
                std::fs::remove_file(&stale)
                    .map_err(|e| format!("removing the stale `{}`: {e}", stale.display()))?;
                removed.push(name.to_string());
            }
        }
    }
    let mut text = String::from(
        "# The files the last `qilc run` wrote here; the next run into this directory removes\n\
         # those it no longer writes (and no other file).\n",
    );
    for n in &names {
        text.push_str(n);
        text.push('\n');
    }
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(removed)
}
