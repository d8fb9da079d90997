//! Checkpoints that survive a kill at any instant (a preempted Slurm job, `kill -9`): the
//! trainer's resume reads either the previous checkpoint or the new one, whole.

use std::path::Path;

use anyhow::{Context, Result};

/// Write a checkpoint all or nothing: into `checkpoint.new/` (state.json last), every file
/// fsynced, then swapped in for `checkpoint/` by two renames. A process killed at any point
/// leaves either the old checkpoint or the new one whole ([`settle`] finishes an
/// interrupted swap), never new weights beside an old state.
pub(super) fn commit(ckpt: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let (new, old) = (ckpt.with_extension("new"), ckpt.with_extension("old"));
    let ctx = |what: &str, p: &Path| format!("{what} {}", p.display());
    if new.exists() {
        std::fs::remove_dir_all(&new).with_context(|| ctx("removing", &new))?;
    }
    std::fs::create_dir_all(&new).with_context(|| ctx("creating", &new))?;
    write(&new)?;
    for e in std::fs::read_dir(&new).with_context(|| ctx("reading", &new))? {
        let p = e.with_context(|| ctx("reading", &new))?.path();
        std::fs::File::open(&p).and_then(|f| f.sync_all()).with_context(|| ctx("syncing", &p))?;
    }
    if old.exists() {
        std::fs::remove_dir_all(&old).with_context(|| ctx("removing", &old))?;
    }
    if ckpt.exists() {
        std::fs::rename(ckpt, &old).with_context(|| ctx("renaming", ckpt))?;
    }
    std::fs::rename(&new, ckpt).with_context(|| ctx("renaming", &new))?;
    if let Some(parent) = ckpt.parent() {
        std::fs::File::open(parent).and_then(|d| d.sync_all()).ok();
    }
    if old.exists() {
        std::fs::remove_dir_all(&old).with_context(|| ctx("removing", &old))?;
    }
    Ok(())
}

/// The state file of the checkpoint a resume would read: `checkpoint/`'s, or that of the whole
/// one a kill left beside it (`settle` makes it `checkpoint/`); `None` when there is none.
pub fn find(ckpt: &Path) -> Option<std::path::PathBuf> {
    [ckpt.to_path_buf(), ckpt.with_extension("new"), ckpt.with_extension("old")]
        .into_iter()
        .map(|d| d.join("state.json"))
        .find(|s| s.exists())
}

/// Finish a checkpoint swap that a killed process left half done: with no `checkpoint/`, a whole
/// `checkpoint.new/` (its state.json is written last) or else `checkpoint.old/` becomes it.
pub(super) fn settle(ckpt: &Path) -> Result<()> {
    let found = find(ckpt);
    if let Some(cand) = found.as_deref().and_then(Path::parent).filter(|d| *d != ckpt) {
        if ckpt.exists() {
            std::fs::remove_dir_all(ckpt).with_context(|| format!("removing {}", ckpt.display()))?;
        }
        std::fs::rename(cand, ckpt).with_context(|| format!("renaming {}", cand.display()))?;
    }
    // what is left beside a whole checkpoint is stale
    for stale in [ckpt.with_extension("new"), ckpt.with_extension("old")] {
        if stale.exists() && ckpt.join("state.json").exists() {
            std::fs::remove_dir_all(&stale).with_context(|| format!("removing {}", stale.display()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_state(dir: &Path, epoch: u32) -> Result<()> {
        std::fs::write(dir.join("policy.ot"), format!("w{epoch}"))?;
        std::fs::write(dir.join("state.json"), format!("{epoch}"))?;
        Ok(())
    }

    #[test]
    fn a_swap_interrupted_anywhere_leaves_one_whole_checkpoint() {
        let d = tempfile::tempdir().unwrap();
        let ck = d.path().join("checkpoint");
        commit(&ck, |p| write_state(p, 1)).unwrap();
        commit(&ck, |p| write_state(p, 2)).unwrap();
        assert_eq!(std::fs::read_to_string(ck.join("state.json")).unwrap(), "2");
        assert!(!ck.with_extension("old").exists() && !ck.with_extension("new").exists());
        // killed while writing the new one: the old one stays
        let _ = commit(&ck, |p| {
            std::fs::write(p.join("policy.ot"), "w3")?;
            anyhow::bail!("killed")
        });
        settle(&ck).unwrap();
        assert_eq!(std::fs::read_to_string(ck.join("policy.ot")).unwrap(), "w2");
        assert!(!ck.with_extension("new").exists(), "the half-written one is cleared away");
        // killed between the two renames: the whole new one wins
        std::fs::create_dir_all(ck.with_extension("new")).unwrap();
        write_state(&ck.with_extension("new"), 3).unwrap();
        std::fs::rename(&ck, ck.with_extension("old")).unwrap();
        settle(&ck).unwrap();
        assert_eq!(std::fs::read_to_string(ck.join("state.json")).unwrap(), "3");
        assert_eq!(std::fs::read_to_string(ck.join("policy.ot")).unwrap(), "w3");
        assert!(!ck.with_extension("old").exists());
        // killed after the old one moved away and before the new one was complete
        std::fs::rename(&ck, ck.with_extension("old")).unwrap();
        std::fs::create_dir_all(ck.with_extension("new")).unwrap();
        std::fs::write(ck.with_extension("new").join("policy.ot"), "w4").unwrap();
        settle(&ck).unwrap();
        assert_eq!(std::fs::read_to_string(ck.join("state.json")).unwrap(), "3");
    }
}
