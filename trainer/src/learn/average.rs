//! Weight averaging of a run's policy snapshots (Izmailov et al., "Averaging Weights Leads to
//! Wider Optima and Better Generalization", 2018): the mean of every variable over the chosen
//! snapshots, the observation normaliser's included. Adversarial training swings from snapshot
//! to snapshot; the average is one policy that does not depend on where training stopped.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

/// The run's policy snapshots (`snapshots/policy_eNNNNN.ot`) with `from <= epoch <= to`, by epoch.
pub fn snapshots_between(run: &Path, from: usize, to: usize) -> Result<Vec<(usize, PathBuf)>> {
    let dir = run.join("snapshots");
    let rd = std::fs::read_dir(&dir).with_context(|| format!("{}: no snapshots folder", dir.display()))?;
    let mut found = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if let Some(epoch) =
            name.strip_prefix("policy_e").and_then(|r| r.strip_suffix(".ot")).and_then(|n| n.parse().ok())
        {
            if (from..=to).contains(&epoch) {
                found.push((epoch, e.path()));
            }
        }
    }
    found.sort();
    Ok(found)
}

/// The mean of each variable over `files` (all must hold the same names and shapes), sorted by
/// name as [`super::net::save_vars`] writes them. Integer variables (none today) are refused.
pub fn average(files: &[PathBuf]) -> Result<Vec<(String, Tensor)>> {
    let first = files.first().context("no snapshots to average")?;
    let load = |p: &Path| -> Result<Vec<(String, Tensor)>> {
        let mut named = Tensor::load_multi(p).with_context(|| format!("{}: not a weights file", p.display()))?;
        named.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(named)
    };
    let mut sum: Vec<(String, Tensor)> = load(first)?
        .into_iter()
        .map(|(n, t)| {
            anyhow::ensure!(t.is_floating_point(), "{}: variable {n} is not floating point", first.display());
            Ok((n, t.to_kind(Kind::Double)))
        })
        .collect::<Result<_>>()?;
    for f in &files[1..] {
        let next = load(f)?;
        let names = |v: &[(String, Tensor)]| v.iter().map(|(n, t)| (n.clone(), t.size())).collect::<Vec<_>>();
        anyhow::ensure!(
            names(&next) == names(&sum),
            "{}: its variables differ from {}'s (another network?)",
            f.display(),
            first.display()
        );
        for ((_, s), (_, t)) in sum.iter_mut().zip(&next) {
            *s += t.to_kind(Kind::Double);
        }
    }
    let n = files.len() as f64;
    Ok(sum.into_iter().map(|(name, s)| (name, (s / n).to_kind(Kind::Float))).collect())
}

/// Average the snapshots of `run` between two epochs into `out` (written safely); returns the
/// epochs averaged.
pub fn write_average(run: &Path, from: usize, to: usize, out: &Path) -> Result<Vec<usize>> {
    let snaps = snapshots_between(run, from, to)?;
    if snaps.is_empty() {
        let range =
            if to == usize::MAX { format!("from epoch {from} on") } else { format!("between epochs {from} and {to}") };
        anyhow::bail!("{}: no snapshots {range}", run.display());
    }
    let files: Vec<PathBuf> = snaps.iter().map(|(_, p)| p.clone()).collect();
    let mean = average(&files)?;
    // through the project's safe output file: a reader never sees half a file
    let mut file = vibe_shared::output::OutputFile::create(out)?;
    Tensor::save_multi_to_stream(&mean, &mut file).with_context(|| format!("writing {}", out.display()))?;
    file.commit()?;
    Ok(snaps.into_iter().map(|(e, _)| e).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_average_is_the_mean_of_each_variable() {
        let dir = tempfile::tempdir().unwrap();
        let snaps = dir.path().join("snapshots");
        std::fs::create_dir(&snaps).unwrap();
        for (epoch, v) in [(100, 1.0f32), (200, 2.0), (300, 6.0)] {
            let named = vec![
                ("a.weight".to_string(), Tensor::from_slice(&[v, 2.0 * v])),
                ("b".to_string(), Tensor::from_slice(&[-v])),
            ];
            Tensor::save_multi(&named, snaps.join(format!("policy_e{epoch:05}.ot"))).unwrap();
        }
        let out = dir.path().join("average.ot");
        assert_eq!(write_average(dir.path(), 150, 300, &out).unwrap(), vec![200, 300]);
        let got = Tensor::load_multi(&out).unwrap();
        let get = |n: &str| Vec::<f32>::try_from(&got.iter().find(|(k, _)| k == n).unwrap().1).unwrap();
        assert_eq!((get("a.weight"), get("b")), (vec![4.0, 8.0], vec![-4.0]));
        let e = write_average(dir.path(), 400, 500, &out).unwrap_err().to_string();
        assert!(e.contains("no snapshots between epochs 400 and 500"), "{e}");
        let other = vec![("c".to_string(), Tensor::from_slice(&[1.0f32]))];
        Tensor::save_multi(&other, snaps.join("policy_e00400.ot")).unwrap();
        let e = format!("{:#}", write_average(dir.path(), 300, 400, &out).unwrap_err());
        assert!(e.contains("policy_e00400.ot") && e.contains("differ"), "{e}");
    }
}
