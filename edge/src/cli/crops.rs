//! `vibe-edge crops`: the appearance model's training crops, with a progress bar.

use std::io::IsTerminal;
use std::time::Instant;

use super::progress_bar;

/// `vibe-edge crops`: cut, write, summarise (a progress bar on a terminal).
pub fn run(args: &crate::appearance::crops::CropsArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let bar = progress_bar(std::io::stderr().is_terminal());
    let report = crate::appearance::crops::make_crops(args, |read, declared| {
        if declared > 0 && bar.length() != Some(declared) {
            bar.set_length(declared);
        }
        bar.set_position(read);
    })?;
    bar.finish_and_clear();
    if let Some((read, last)) = report.video_ended_early {
        eprintln!(
            "warning: {} ended after {read} frames but tracklets go on to frame {last}: their later crops are missing",
            args.video.display()
        );
    }
    let [p, v] = report.crops;
    eprintln!(
        "{} frames: {p} person and {v} vehicle crops of {} tracklets{} written to {} ({:.1} s)",
        report.manifest.frames,
        report.tracklets,
        if args.gt.is_some() {
            format!(", {} with a gt id ({} identities)", report.with_gt, report.gt_ids)
        } else {
            String::new()
        },
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
